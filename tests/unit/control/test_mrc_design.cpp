#include <algorithm>
#include <cmath>
#include <numbers>

#include <gtest/gtest.h>

#include "control/butterworth.hpp"
#include "control/loop_analysis.hpp"
#include "control/mrc_design.hpp"
#include "support/alloc_counter.hpp"

namespace nc = nanomrac::control;
constexpr double kTwoPi = 2.0 * std::numbers::pi;

namespace {
const nc::PlantParameters kCases[] = {nc::table1::kWithPayload, nc::table1::kWithoutPayload};
}

TEST(MrcDesign, ComplementarySensitivityEqualsReferenceModel) {
  const nc::DesignSpec spec = nc::DesignSpec::paper();
  for (const auto& p : kCases) {
    const nc::MrcDesign d = nc::design_mrc(p, spec);
    const nc::NominalLoop loop(p, spec, d.theta);
    // Wm from its own closed form: 7th-order Butterworth at 900 Hz.
    const nc::TransferFunction wm = nc::butterworth_lowpass(7, kTwoPi * 900.0);
    double worst = 0.0;
    for (double f : nc::log_space(1.0, 20000.0, 3000)) {
      const nc::Complex s(0.0, kTwoPi * f);
      worst = std::max(worst, std::abs(loop.T(s) - wm(s)) / std::abs(wm(s)));
    }
    EXPECT_LT(worst, 1e-9) << "b0 = " << p.b0;
  }
}

TEST(MrcDesign, BezoutResidualAndConditioning) {
  for (const auto& p : kCases) {
    const nc::MrcDesign d = nc::design_mrc(p, nc::DesignSpec::paper());
    EXPECT_LT(d.residual, 1e-13);
    EXPECT_LT(d.bezout_residual, 1e-12);
    EXPECT_GT(d.condition, 1.0);
    EXPECT_LT(d.condition, 1e6);  // the raw matrix spans ~45 orders of magnitude
    EXPECT_NEAR(d.theta.c0, std::pow(kTwoPi * 900.0, 7) / (p.b0 * std::pow(kTwoPi * 1100.0, 4)), 1e-12 * d.theta.c0);
  }
}

TEST(MrcDesign, SylvesterAgreesWithPolynomialDivision) {
  // Independent route to eq. (7): theta1^T alpha = quotient of Lambda (Rp - Rm) by Rp, and
  // kp (theta2^T alpha + theta3 Lambda) = the remainder.
  const nc::DesignSpec spec = nc::DesignSpec::paper();
  const nc::PlantParameters p = nc::table1::kWithPayload;
  const nc::MrcDesign d = nc::design_mrc(p, spec);
  const nc::ReferenceModel m = nc::reference_model(spec);
  const double wn = m.omega_n;
  const nc::Polynomial rp = nc::design_plant_den_scaled(p, spec.omega_c, wn);
  const auto [q, r] = nc::Polynomial::divide(m.Lambda_bar * (rp - m.Rm_bar), rp);
  const double kp_bar = nc::design_plant_gain(p, spec.omega_c) / std::pow(wn, 7);
  const double theta3 = r.coeff(6) / kp_bar;  // Lambda is monic
  EXPECT_NEAR(d.theta.theta3, theta3, 1e-10 * std::abs(theta3));
  const nc::ScaledTheta s = nc::to_scaled(d.theta, wn);
  for (int k = 0; k < 6; ++k) {
    EXPECT_NEAR(s.theta1_bar[k], q.coeff(k), 1e-10 * std::max(1.0, std::abs(q.coeff(k)))) << k;
    const double t2 = (r.coeff(k) - kp_bar * theta3 * m.Lambda_bar.coeff(k)) / kp_bar;
    EXPECT_NEAR(s.theta2_bar[k], t2, 1e-9 * std::max(1.0, std::abs(t2))) << k;
  }
}

TEST(MrcDesign, ClosedLoopPolesAreLambdaAndRm) {
  const nc::DesignSpec spec = nc::DesignSpec::paper();
  const nc::MrcDesign d = nc::design_mrc(nc::table1::kWithPayload, spec);
  const nc::NominalLoop loop(nc::table1::kWithPayload, spec, d.theta);
  auto poles = loop.closed_loop_poles();
  ASSERT_EQ(poles.size(), 19u);  // 7 plant + 6 + 6 filter states
  std::vector<nc::Complex> want = nc::butterworth_poles(6, spec.omega_l);
  const auto lam = want;
  want.insert(want.end(), lam.begin(), lam.end());  // Lambda appears twice (Lambda^2 Rm)
  for (const auto& r : nc::butterworth_poles(7, spec.omega_m)) want.push_back(r);
  // The characteristic polynomial rebuilt from the computed poles equals Lambda^2 Rm:
  // symmetric functions of a root cluster are well conditioned even where the double
  // roots of Lambda individually are not.
  const nc::ReferenceModel m = nc::reference_model(spec);
  std::vector<nc::Complex> scaled;
  for (const auto& p : poles) scaled.push_back(p / loop.omega_n());
  const nc::Polynomial from_poles = nc::Polynomial::from_roots(scaled);
  const nc::Polynomial expected = m.Lambda_bar * m.Lambda_bar * m.Rm_bar;
  for (int k = 0; k <= 19; ++k)
    EXPECT_NEAR(from_poles.coeff(k), expected.coeff(k), 1e-9 * std::max(1.0, std::abs(expected.coeff(k)))) << k;
  // Pole by pole (greedy matching): a double root perturbed by eps moves by ~sqrt(eps cond).
  for (const auto& w : want) {
    auto it = std::min_element(poles.begin(), poles.end(),
                               [&](const nc::Complex& a, const nc::Complex& b) { return std::abs(a - w) < std::abs(b - w); });
    ASSERT_NE(it, poles.end());
    EXPECT_LT(std::abs(*it - w) / std::abs(w), 2e-5) << w.real() << "+" << w.imag() << "j";
    poles.erase(it);
  }
  EXPECT_TRUE(loop.stable());
}

TEST(MrcDesign, SensitivityBandwidthNearPapersNinetyHertz) {
  const nc::DesignSpec spec = nc::DesignSpec::paper();
  const nc::MrcDesign d = nc::design_mrc(nc::table1::kWithPayload, spec);
  const nc::NominalLoop loop(nc::table1::kWithPayload, spec, d.theta);
  const nc::LoopReport r = nc::analyse(loop, nc::UncertaintyModel{});
  ASSERT_TRUE(r.s_bandwidth_hz.has_value());
  EXPECT_GT(*r.s_bandwidth_hz, 80.0);
  EXPECT_LT(*r.s_bandwidth_hz, 100.0);
  ASSERT_TRUE(r.t_bandwidth_hz.has_value());
  EXPECT_NEAR(*r.t_bandwidth_hz, 900.0, 1e-6);  // T = Wm, Butterworth -3 dB at fm
  EXPECT_LT(r.max_relative_deviation_from_wm, 1e-9);
  EXPECT_TRUE(r.stable);
  // |S(j w_bw)| = 1/sqrt(2) at the reported frequency.
  EXPECT_NEAR(std::abs(loop.S({0.0, kTwoPi * *r.s_bandwidth_hz})), 1.0 / std::sqrt(2.0), 1e-9);
}

TEST(MrcDesign, MapperIsAllocationFreeAndMatchesDesign) {
  const nc::DesignSpec spec = nc::DesignSpec::paper();
  nc::SylvesterMapper mapper(spec);
  nc::ThetaC theta;
  nc::MapInfo info;
  nanomrac::testing::ScopedAllocCount count;
  nc::MapStatus st = nc::MapStatus::kOk;
  for (int i = 0; i < 100; ++i) st = mapper.map(nc::table1::kWithPayload, theta, &info);
  EXPECT_EQ(count.count(), 0u);
  EXPECT_EQ(st, nc::MapStatus::kOk);
  EXPECT_GT(info.rcond, 1e-8);
}

TEST(MrcDesign, MapperRefusesBadParameters) {
  nc::SylvesterMapper mapper(nc::DesignSpec::paper());
  nc::ThetaC theta;
  EXPECT_EQ(mapper.map({NAN, 127.0, 18.1e6}, theta), nc::MapStatus::kNonFiniteInput);
  EXPECT_EQ(mapper.map({0.0, 127.0, 18.1e6}, theta), nc::MapStatus::kZeroGain);
  // Negative damping (as in Table III case 3) is a valid estimate: the MRC places the poles anyway.
  EXPECT_EQ(mapper.map({2.46e6, -95.0, 17.1e6}, theta), nc::MapStatus::kOk);
}

TEST(MrcDesign, SpecValidationNamesTheValue) {
  auto expect_msg = [](const nc::DesignSpec& s, const std::string& needle) {
    try {
      nc::validate(s);
      ADD_FAILURE() << "accepted " << needle;
    } catch (const std::invalid_argument& e) {
      EXPECT_NE(std::string(e.what()).find(needle), std::string::npos) << e.what();
    }
  };
  expect_msg(nc::DesignSpec::from_hz(25000.0, 900.0, 900.0), "fc = 25000");
  expect_msg(nc::DesignSpec::from_hz(1100.0, -1.0, 900.0), "fm = -1");
  expect_msg(nc::DesignSpec::from_hz(1100.0, 900.0, NAN), "fl = nan");
  expect_msg(nc::DesignSpec::from_hz(1100.0, 900.0, 900.0, 0.0), "fs = 0");
}

TEST(MrcDesign, ScaledThetaRoundTrip) {
  const nc::MrcDesign d = nc::design_mrc(nc::table1::kWithPayload, nc::DesignSpec::paper());
  const nc::ThetaC back = nc::from_scaled(nc::to_scaled(d.theta, d.omega_n), d.omega_n);
  for (int k = 0; k < 6; ++k) {
    EXPECT_NEAR(back.theta1[k], d.theta.theta1[k], 1e-14 * std::abs(d.theta.theta1[k]));
    EXPECT_NEAR(back.theta2[k], d.theta.theta2[k], 1e-14 * std::abs(d.theta.theta2[k]));
  }
}

// The DC group delay (the lag behind a ramp) against closed forms: a first-order lag's time
// constant; a lead-lag (s + z)/(s + p): 1/p - 1/z; the Butterworth filters of the design,
// whose denominators' s coefficient is 1/sin(pi/2n) in s/wc (sqrt(2) for n = 2); and the
// design's Wm, the 7th-order Butterworth at 900 Hz (0.795 ms), and Wa at 1100 Hz (0.205 ms).
TEST(TransferFunction, DcGroupDelayIsTheLagBehindARamp) {
  const double tau = 3e-3;
  EXPECT_NEAR(nc::TransferFunction::from_raw({1.0}, {1.0, tau}, 100.0).dc_group_delay(), tau, 1e-15);
  const double z = 2000.0, p = 300.0;
  EXPECT_NEAR(nc::TransferFunction::from_raw({z, 1.0}, {p, 1.0}, 500.0).dc_group_delay(), 1.0 / p - 1.0 / z, 1e-15);
  for (int n : {1, 2, 3, 7}) {
    const double wc = kTwoPi * 900.0;
    EXPECT_NEAR(nc::butterworth_lowpass(n, wc).dc_group_delay(), 1.0 / std::sin(std::numbers::pi / (2 * n)) / wc, 1e-12)
        << "order " << n;
  }
  const nc::DesignSpec spec = nc::DesignSpec::paper();
  const double wm = nc::reference_model(spec).Wm().dc_group_delay();
  EXPECT_NEAR(wm, 1.0 / std::sin(std::numbers::pi / 14.0) / (kTwoPi * 900.0), 1e-12);
  EXPECT_NEAR(wm, 0.795e-3, 0.001e-3);
  EXPECT_NEAR(nc::filter_tf(spec.omega_c, spec.omega_n()).dc_group_delay(), std::sqrt(2.0) / (kTwoPi * 1100.0), 1e-12);
  EXPECT_THROW((void)nc::TransferFunction::from_raw({1.0}, {0.0, 1.0}, 1.0).dc_group_delay(), std::invalid_argument);
}
