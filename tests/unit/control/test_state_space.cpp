#include <cmath>
#include <numbers>

#include <gtest/gtest.h>

#include "control/butterworth.hpp"
#include "control/plant_model.hpp"
#include "control/state_space.hpp"

namespace nc = nanomrac::control;
constexpr double kTwoPi = 2.0 * std::numbers::pi;

TEST(StateSpace, RealizationMatchesTransferFunction) {
  const nc::TransferFunction h = nc::butterworth_bandpass(2, 475.0, 900.0);
  const nc::StateSpace ss = nc::realize(h);
  EXPECT_EQ(ss.order(), 4);
  for (double f : {1.0, 100.0, 653.8, 5000.0}) {
    const nc::Complex s(0.0, kTwoPi * f);
    EXPECT_NEAR(std::abs(ss.response(s) - h(s)) / std::abs(h(s)), 0.0, 1e-11) << f;
  }
  // Well scaled: entries of A are O(omega), not O(omega^k).
  EXPECT_LT(ss.A.cwiseAbs().maxCoeff(), 10.0 * kTwoPi * 900.0);
}

TEST(StateSpace, DesignPlantChainEqualsGp) {
  for (const auto& p : {nc::table1::kWithPayload, nc::table1::kWithoutPayload}) {
    const double wc = kTwoPi * 1100.0;
    const nc::StateSpace chain = nc::design_plant_ss(p, wc);
    const nc::TransferFunction gp = nc::design_plant_tf(p, wc, kTwoPi * 950.0);
    EXPECT_EQ(chain.order(), 7);
    for (double f : {0.5, 50.0, 677.0, 744.0, 1100.0, 19000.0}) {
      const nc::Complex s(0.0, kTwoPi * f);
      // Independent closed form: (1/s) Wa Gm Wr.
      const nc::Complex wa = wc * wc / (s * s + std::sqrt(2.0) * wc * s + wc * wc);
      const nc::Complex want = wa * wa * p.b0 / (s * s + p.a1 * s + p.a0) / s;
      EXPECT_NEAR(std::abs(chain.response(s) - want) / std::abs(want), 0.0, 1e-11) << f;
      EXPECT_NEAR(std::abs(gp(s) - want) / std::abs(want), 0.0, 1e-11) << f;
    }
  }
}

TEST(PlantModel, TableOneDerivedQuantities) {
  // Table I lists b0/a0, f0 and zeta derived from b0, a1, a0; the paper derived them from
  // unrounded fits, so they agree with the rounded b0, a1, a0 to about 0.6 %.
  auto near_rel = [](double got, double want) { EXPECT_NEAR(got / want, 1.0, 0.006) << got << " vs " << want; };
  near_rel(nc::table1::kWithPayload.dc_gain(), 0.109);
  near_rel(nc::table1::kWithPayload.f0_hz(), 677.0);
  near_rel(nc::table1::kWithPayload.zeta(), 0.0149);
  near_rel(nc::table1::kWithoutPayload.dc_gain(), 0.107);
  near_rel(nc::table1::kWithoutPayload.f0_hz(), 744.0);
  near_rel(nc::table1::kWithoutPayload.zeta(), 0.0140);
}

TEST(PlantModel, ValidationNamesTheParameter) {
  try {
    nc::validate(nc::PlantParameters{1.97e6, -3.0, 18.1e6});
    FAIL();
  } catch (const std::invalid_argument& e) {
    const std::string m = e.what();
    EXPECT_NE(m.find("a1"), std::string::npos) << m;
    EXPECT_NE(m.find("out of range (0, 1e+06]"), std::string::npos) << m;
  }
  EXPECT_THROW(nc::validate(nc::PlantParameters{1e13, 127.0, 18.1e6}), std::invalid_argument);  // no such stage
  EXPECT_THROW(nc::validate(nc::PlantParameters{NAN, 127.0, 18.1e6}), std::invalid_argument);
  EXPECT_THROW(nc::validate(nc::PlantParameters{1.97e6, 127.0, 0.0}), std::invalid_argument);
}
