#include <cmath>

#include <gtest/gtest.h>

#include "control/butterworth.hpp"
#include "estimation/estimator.hpp"
#include "estimation/prefilter.hpp"
#include "support/alloc_counter.hpp"
#include "twin/twin.hpp"

namespace ne = nanomrac::estimation;
namespace nc = nanomrac::control;
namespace nt = nanomrac::twin;

namespace {
nt::TwinParams ideal_twin(const nc::PlantParameters& p) {
  nt::TwinParams t;
  t.mode = nt::TwinParams::Mode::kIdeal;
  t.before = p;
  return t;
}
// Persistently exciting open-loop input: three sines inside the pre-filter bands (V).
// Kept moderate: with the paper's Gamma the integral law's h * eig(Gamma R) grows with
// the excitation, and 4x these amplitudes pass BS3's stability limit (~2.5) after 1 s —
// the numerical instability the paper warns of in Section IV-B.
double pe_input(double t) {
  return 1.2 * std::sin(2 * M_PI * 50.0 * t) + 0.5 * std::sin(2 * M_PI * 600.0 * t) + 0.4 * std::sin(2 * M_PI * 820.0 * t);
}
}  // namespace

TEST(Prefilter, PaperShapeAndRelativeDegree) {
  const ne::PrefilterSpec spec;
  const nc::TransferFunction wp = ne::prefilter_tf(spec, 5000.0);
  EXPECT_GE(wp.relative_degree(), 2);
  // Wp = W1 + k2 W2 (eq. 11), checked against the two band-passes built independently.
  const nc::TransferFunction w1 = nc::butterworth_bandpass(2, 475.0, 900.0);
  const nc::TransferFunction w2 = nc::butterworth_bandpass(2, 40.0, 60.0);
  for (double f : {1.0, 50.0, 300.0, 653.8, 900.0, 5000.0})
    EXPECT_NEAR(std::abs(wp.at_hz(f) - (w1.at_hz(f) + 0.01 * w2.at_hz(f))), 0.0, 1e-12) << f;
  EXPECT_NEAR(std::abs(wp.at_hz(std::sqrt(475.0 * 900.0))), 1.0, 0.02);
  ne::PrefilterSpec none;
  none.kind = ne::PrefilterSpec::Kind::kNone;
  EXPECT_EQ(ne::prefilter_tf(none, 5000.0).relative_degree(), 2);
  EXPECT_NEAR(std::abs(ne::prefilter_tf(none, 5000.0).at_hz(10.0)), 1.0, 1e-6);
}

TEST(Prefilter, BadValuesAreNamed) {
  ne::PrefilterSpec p;
  p.w1_hi_hz = 400.0;
  try {
    ne::validate(p, 40000.0);
    FAIL();
  } catch (const std::invalid_argument& e) {
    EXPECT_NE(std::string(e.what()).find("w1_hi_hz = 400"), std::string::npos) << e.what();
  }
  p = {};
  p.fr_hz = 5.0;
  EXPECT_THROW(ne::validate(p, 40000.0), std::invalid_argument);
  p = {};
  p.w1_order = 1;  // relative degree 1: s^2 Wp improper
  EXPECT_THROW(ne::validate(p, 40000.0), std::invalid_argument);
  EXPECT_THROW(ne::parse_prefilter_kind("fancy"), std::invalid_argument);
}

class EstimatorConverges : public ::testing::TestWithParam<ne::LawKind> {};

TEST_P(EstimatorConverges, ToTheExactParametersOnTheIdealPlant) {
  const nc::PlantParameters truth = nc::table1::kWithoutPayload;
  nt::DigitalTwin plant(ideal_twin(truth));
  ne::EstimatorConfig cfg;
  cfg.law.kind = GetParam();
  // The instantaneous-cost gradient has no 1/kappa averaging: h Gamma phi phi^T / m^2 must
  // stay inside BS3's stability region, so it needs a smaller Gamma than the paper's.
  if (GetParam() == ne::LawKind::kGradient) cfg.law.gamma = {5e5, 5.0, 5e6};
  cfg.map_every = 40;
  ne::Estimator est(cfg, {0.7 * truth.b0, 0.7 * truth.a1, 0.7 * truth.a0});
  double u_prev = 0.0;
  const int n = 3 * 40000;
  for (int k = 0; k < n; ++k) {
    const double y = plant.read_adc();
    const double u = pe_input(k / 40000.0);
    plant.write_dac(u);
    (void)est.step(u_prev, y);
    u_prev = u;
  }
  const nc::PlantParameters e = est.estimate();
  EXPECT_NEAR(e.b0 / truth.b0, 1.0, 1e-3);
  EXPECT_NEAR(e.a1 / truth.a1, 1.0, 1e-3);
  EXPECT_NEAR(e.a0 / truth.a0, 1.0, 1e-3);
  EXPECT_EQ(est.refusals(), 0u);
  EXPECT_EQ(est.theta_c_sequence(), static_cast<std::uint64_t>(n / 40));
}

INSTANTIATE_TEST_SUITE_P(AllLaws, EstimatorConverges,
                         ::testing::Values(ne::LawKind::kIntegral, ne::LawKind::kGradient, ne::LawKind::kLeastSquares),
                         [](const auto& info) { return std::string(ne::to_string(info.param)) == "least-squares" ? std::string("least_squares") : std::string(ne::to_string(info.param)); });

TEST(Estimator, ProjectionKeepsEstimatesInsideTheBounds) {
  const nc::PlantParameters truth = nc::table1::kWithoutPayload;
  nt::DigitalTwin plant(ideal_twin(truth));
  ne::EstimatorConfig cfg;
  cfg.law.projection = true;
  // Bounds that exclude the truth from above for b0 and below for a1.
  cfg.law.lower = {1.0e6, 140.0, 1.0e7};
  cfg.law.upper = {2.0e6, 400.0, 3.0e7};
  ne::Estimator est(cfg, {1.8e6, 150.0, 2.0e7});
  double u_prev = 0.0;
  for (int k = 0; k < 40000; ++k) {
    const double y = plant.read_adc();
    const double u = pe_input(k / 40000.0);
    plant.write_dac(u);
    (void)est.step(u_prev, y);
    u_prev = u;
    const auto e = est.estimate();
    ASSERT_GE(e.b0, 1.0e6);
    ASSERT_LE(e.b0, 2.0e6);
    ASSERT_GE(e.a1, 140.0);
    ASSERT_LE(e.a1, 400.0);
    ASSERT_GE(e.a0, 1.0e7);
    ASSERT_LE(e.a0, 3.0e7);
  }
  EXPECT_DOUBLE_EQ(est.estimate().b0, 2.0e6);  // pressed against the bound the truth lies beyond
  EXPECT_DOUBLE_EQ(est.estimate().a1, 140.0);
}

TEST(Estimator, RefusedThetaCLeavesTheLastGoodOneInForce) {
  ne::EstimatorConfig cfg;
  cfg.map_every = 1;
  ne::Estimator est(cfg, nc::table1::kWithoutPayload);
  const nc::ThetaC before = est.theta_c();
  const auto seq = est.theta_c_sequence();
  // A NaN sample poisons the estimate: every mapping from now on is refused.
  (void)est.step(0.0, NAN);
  for (int k = 0; k < 10; ++k) (void)est.step(0.0, 0.0);
  EXPECT_EQ(est.refusals(), 11u);
  EXPECT_EQ(est.theta_c_sequence(), seq);
  EXPECT_EQ(est.theta_c().theta1, before.theta1);
  EXPECT_EQ(est.theta_c().c0, before.c0);
  EXPECT_EQ(est.last_refusal(), nc::ThetaCheck::kNonFinite);
  // An estimate with the wrong gain sign is refused by the check, not by the mapping.
  nc::ThetaC out;
  const auto r = est.try_map({-2e6, 130.0, 2e7}, out);
  EXPECT_FALSE(r.accepted);
  EXPECT_EQ(r.check, nc::ThetaCheck::kWrongGainSign);
}

TEST(Estimator, DeadZoneStopsAdaptationOnSmallErrors) {
  ne::EstimatorConfig cfg;
  cfg.law.dead_zone = 1e9;  // everything is "small"
  ne::Estimator est(cfg, {2e6, 100.0, 2e7});
  nt::DigitalTwin plant(ideal_twin(nc::table1::kWithoutPayload));
  double u_prev = 0.0;
  for (int k = 0; k < 4000; ++k) {
    const double y = plant.read_adc();
    const double u = pe_input(k / 40000.0);
    plant.write_dac(u);
    (void)est.step(u_prev, y);
    u_prev = u;
  }
  EXPECT_DOUBLE_EQ(est.estimate().b0, 2e6);
  EXPECT_TRUE(est.law().last_in_dead_zone());
}

TEST(Estimator, StepAllocatesNothing) {
  ne::EstimatorConfig cfg;
  cfg.map_every = 1;  // mapping and check every sample, the worst case
  for (auto kind : {ne::LawKind::kIntegral, ne::LawKind::kGradient, ne::LawKind::kLeastSquares}) {
    cfg.law.kind = kind;
    ne::Estimator est(cfg, nc::table1::kWithoutPayload);
    nanomrac::testing::ScopedAllocCount count;
    for (int k = 0; k < 2000; ++k) (void)est.step(std::sin(k * 1e-2), 0.1 * std::cos(k * 1e-2));
    EXPECT_EQ(count.count(), 0u) << ne::to_string(kind);
  }
}

TEST(Estimator, BadConfigurationIsNamed) {
  ne::EstimatorConfig cfg;
  cfg.map_every = 0;
  EXPECT_THROW(ne::Estimator(cfg, nc::table1::kWithoutPayload), std::invalid_argument);
  cfg = {};
  cfg.law.kappa = -1.0;
  try {
    ne::Estimator e(cfg, nc::table1::kWithoutPayload);
    FAIL();
  } catch (const std::invalid_argument& e) {
    EXPECT_NE(std::string(e.what()).find("kappa"), std::string::npos);
  }
  cfg = {};
  EXPECT_THROW(ne::Estimator(cfg, {-1.0, 1.0, 1.0}), std::invalid_argument);  // no usable initial theta_c
  EXPECT_THROW(ne::parse_law_kind("kalman"), std::invalid_argument);
}
