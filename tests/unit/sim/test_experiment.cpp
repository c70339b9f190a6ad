#include <cmath>
#include <cstring>

#include <gtest/gtest.h>

#include "sim/experiment.hpp"

namespace ns = nanomrac::sim;
namespace nt = nanomrac::twin;
namespace nc = nanomrac::control;
namespace nl = nanomrac::loop;

TEST(Experiment, PresetsAreTheTableThreeCases) {
  EXPECT_FALSE(nl::preset("payload-step").payload_at_start);
  EXPECT_DOUBLE_EQ(nl::preset("payload-step").change_time_s, 5.0);
  EXPECT_FALSE(nl::preset("stationary-1").payload_at_start);
  EXPECT_TRUE(nl::preset("stationary-2").payload_at_start);
  EXPECT_DOUBLE_EQ(nl::preset("stationary-3").amplitude_um, 6.0);
  EXPECT_THROW(nl::preset("fig12"), std::invalid_argument);
  EXPECT_DOUBLE_EQ(nl::triangle(0.005, 3.0, 50.0), 3.0);
  EXPECT_DOUBLE_EQ(nl::triangle(0.015, 3.0, 50.0), -3.0);
}

TEST(Experiment, IdealPlantFromSeventyPercentConverges) {
  ns::SimConfig c;
  c.experiment = nl::preset("payload-step");
  c.twin.mode = nt::TwinParams::Mode::kIdeal;
  c.experiment.initial_estimate_scale = 0.7;
  c.record_every = 1000;
  const ns::SimResult r = ns::run(c);
  ASSERT_FALSE(r.diverged) << r.diverged_what;
  EXPECT_EQ(r.truth_before, nc::table1::kWithoutPayload);
  EXPECT_EQ(r.truth_after, nc::table1::kWithPayload);
  for (const auto& t : {r.convergence.b0, r.convergence.a1, r.convergence.a0}) {
    ASSERT_TRUE(t.has_value());
    EXPECT_LE(*t, 0.1);
  }
  for (const auto& t : {r.convergence_after_change.b0, r.convergence_after_change.a1, r.convergence_after_change.a0}) {
    ASSERT_TRUE(t.has_value());
    EXPECT_LE(*t, 0.6);
  }
  EXPECT_NEAR(r.final_estimate.b0 / nc::table1::kWithPayload.b0, 1.0, 1e-3);
  EXPECT_NEAR(r.final_estimate.a1 / nc::table1::kWithPayload.a1, 1.0, 1e-3);
  EXPECT_NEAR(r.final_estimate.a0 / nc::table1::kWithPayload.a0, 1.0, 1e-3);
  EXPECT_LT(r.tracking.rmse_rel, 0.01);  // the sampled-data limit of a 40 kHz loop
  EXPECT_EQ(r.refusals, 0u);
}

TEST(Experiment, SameSeedSameRun) {
  auto run = [](std::uint64_t seed) {
    ns::SimConfig c;
    c.experiment = nl::preset("payload-step");
    c.experiment.duration_s = 0.3;
    c.experiment.change_time_s = 0.15;
    c.twin.seed = seed;
    return ns::run(c);
  };
  const ns::SimResult a = run(5), b = run(5), d = run(6);
  ASSERT_EQ(a.trace.y.size(), b.trace.y.size());
  EXPECT_EQ(0, std::memcmp(a.trace.y.data(), b.trace.y.data(), a.trace.y.size() * sizeof(double)));
  EXPECT_EQ(0, std::memcmp(a.trace.b0.data(), b.trace.b0.data(), a.trace.b0.size() * sizeof(double)));
  EXPECT_NE(a.trace.y, d.trace.y);
}

TEST(Experiment, DivergenceIsReportedNotNumbers) {
  ns::SimConfig c;
  c.experiment = nl::preset("stationary-1");
  c.experiment.duration_s = 1.0;
  c.estimator.law.gamma = {5e9, 5e4, 5e10};  // 1000x the paper's: BS3 at 40 kHz is unstable
  c.record_every = 1000;
  const ns::SimResult r = ns::run(c);
  EXPECT_TRUE(r.diverged);
  EXPECT_FALSE(r.diverged_what.empty());
  EXPECT_LT(r.diverged_at_s, 1.0);
}

TEST(Experiment, TwinTruthIsTheEffectiveGain) {
  nt::TwinParams t;
  const nc::PlantParameters eff = ns::effective_parameters(t, nc::table1::kWithPayload, 23.0);
  const nt::PiezoHysteresis h(t.hysteresis, 1.0 / 40000.0);
  EXPECT_DOUBLE_EQ(eff.b0, nc::table1::kWithPayload.b0 * h.describing_gain(23.0));
  EXPECT_DOUBLE_EQ(eff.a0, nc::table1::kWithPayload.a0);
  t.mode = nt::TwinParams::Mode::kIdeal;
  EXPECT_EQ(ns::effective_parameters(t, nc::table1::kWithPayload, 23.0), nc::table1::kWithPayload);
}

TEST(Experiment, BadConfigurationIsNamed) {
  ns::SimConfig c;
  c.experiment.duration_s = -1.0;
  try {
    ns::run(c);
    FAIL();
  } catch (const std::invalid_argument& e) {
    EXPECT_NE(std::string(e.what()).find("duration"), std::string::npos);
  }
  c = {};
  c.experiment.initial_estimate_scale = 0.0;
  EXPECT_THROW(ns::run(c), std::invalid_argument);
}

TEST(Experiment, HarmonicFeedforwardRemovesTheHysteresisError) {
  ns::SimConfig c;
  c.experiment = nl::preset("stationary-1");
  c.experiment.duration_s = 4.0;
  c.record_every = 1000;
  const ns::SimResult paper = ns::run(c);
  c.harmonics = 8;
  const ns::SimResult afc = ns::run(c);
  ASSERT_FALSE(paper.diverged);
  ASSERT_FALSE(afc.diverged);
  EXPECT_GT(paper.tracking.rmse_rel, 0.03);
  EXPECT_LT(afc.tracking.rmse_rel, 0.5 * paper.tracking.rmse_rel);
  EXPECT_LT(afc.tracking.rmse_rel, 0.01);
}

// A run's samples carry what the DAC holds (loop::Daq::held), not the law's unquantised
// output: every u of a twin run is a whole number of DAC codes (20 V / 2^16 at the DAC,
// times the amplifier's gain 20), and they are not all zero.
TEST(Experiment, TheSamplesUIsWhatTheDacHolds) {
  ns::SimConfig c;
  c.experiment = nl::preset("stationary-1");
  c.experiment.duration_s = 0.05;
  c.record_every = 1;
  const ns::SimResult r = ns::run(c);
  ASSERT_FALSE(r.trace.u.empty());
  const double step = 20.0 / 65536.0 * 20.0;
  std::size_t off_grid = 0, nonzero = 0;
  for (const double u : r.trace.u) {
    off_grid += u / step != std::round(u / step);
    nonzero += u != 0.0;
  }
  EXPECT_EQ(off_grid, 0u);
  EXPECT_GT(nonzero, r.trace.u.size() / 2);
}
