#include <cmath>
#include <numbers>

#include <gtest/gtest.h>

#include "control/loop_analysis.hpp"

namespace nc = nanomrac::control;
constexpr double kTwoPi = 2.0 * std::numbers::pi;

TEST(Uncertainty, GainOnlyWeightIsFlat) {
  nc::UncertaintyModel u;  // gain in [1, 1.9], nominal stage only
  for (double f : {0.1, 100.0, 700.0, 20000.0}) EXPECT_NEAR(u.weight(f, nc::table1::kWithPayload), 0.9, 1e-12);
  u.gain_decrease = 0.95;
  EXPECT_NEAR(u.weight(10.0, nc::table1::kWithPayload), 0.95, 1e-12);
}

TEST(Uncertainty, PayloadChangeDominatesAtTheResonances) {
  nc::UncertaintyModel u;
  u.configurations = {nc::table1::kWithPayload, nc::table1::kWithoutPayload};
  const auto& nominal = nc::table1::kWithoutPayload;
  // At the with-payload resonance (677 Hz) the relative change is |Gm1/Gm2 - 1|, large.
  const nc::Complex s(0.0, kTwoPi * 677.0);
  const auto gm = [&](const nc::PlantParameters& p) { return p.b0 / (s * s + p.a1 * s + p.a0); };
  const double closed_form = std::abs(1.9 * gm(nc::table1::kWithPayload) / gm(nominal) - 1.0);
  EXPECT_NEAR(u.weight(677.0, nominal), closed_form, 1e-9 * closed_form);
  EXPECT_GT(u.weight(677.0, nominal), 5.0);
}

TEST(LoopAnalysis, PapersTuningSatisfiesEq10WithTheDefaultWeight) {
  const nc::DesignSpec spec = nc::DesignSpec::paper();
  for (const auto& p : {nc::table1::kWithPayload, nc::table1::kWithoutPayload}) {
    const nc::MrcDesign d = nc::design_mrc(p, spec);
    const nc::LoopReport r = nc::analyse(nc::NominalLoop(p, spec, d.theta), nc::UncertaintyModel{});
    EXPECT_TRUE(r.robustness_satisfied);
    EXPECT_LT(r.robustness.value, 1.0);
    // |F Wm| -> 1 at DC (S -> 0), so the margin is at least the gain uncertainty.
    EXPECT_GE(r.robustness.value, 0.899);
  }
}

TEST(LoopAnalysis, NoFixedDesignToleratesThePayloadChange) {
  // The payload shifts a resonance with zeta ~ 0.015 by 67 Hz; a fixed MRC cannot cover
  // that robustly, which is the case for adaptation.
  nc::UncertaintyModel u;
  u.configurations = {nc::table1::kWithPayload, nc::table1::kWithoutPayload};
  const nc::DesignSpec spec = nc::DesignSpec::paper();
  const nc::MrcDesign d = nc::design_mrc(nc::table1::kWithPayload, spec);
  const nc::LoopReport r = nc::analyse(nc::NominalLoop(nc::table1::kWithPayload, spec, d.theta), u);
  EXPECT_FALSE(r.robustness_satisfied);
  EXPECT_GT(r.robustness.f_hz, 600.0);
  EXPECT_LT(r.robustness.f_hz, 800.0);
}

TEST(LoopAnalysis, MismatchedThetaIsDetectedAsUnstable) {
  // theta_c designed for fm = 900 Hz applied to a stage with a 2.5x higher gain and a
  // much stiffer spring: the loop is no longer Lambda^2 Rm, and here it is unstable.
  const nc::DesignSpec spec = nc::DesignSpec::paper();
  const nc::MrcDesign d = nc::design_mrc(nc::table1::kWithPayload, spec);
  const nc::PlantParameters other{5.0e6, 20.0, 60e6};
  const nc::NominalLoop loop(other, spec, d.theta);
  EXPECT_FALSE(loop.stable());
}

TEST(LoopAnalysis, PeakAndCrossingHelpers) {
  const auto grid = nc::log_space(1.0, 1000.0, 200);
  const auto peak = nc::peak_of([](double f) { return -std::pow(std::log(f / 123.4), 2); }, grid);
  EXPECT_NEAR(peak.f_hz, 123.4, 1e-4);
  const auto c = nc::first_crossing([](double f) { return f; }, 77.7, true, grid);
  ASSERT_TRUE(c.has_value());
  EXPECT_NEAR(*c, 77.7, 1e-9);
  EXPECT_FALSE(nc::first_crossing([](double) { return 0.0; }, 1.0, true, grid).has_value());
}
