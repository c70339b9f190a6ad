#include <cmath>

#include <Eigen/Core>
#include <gtest/gtest.h>

#include "control/harmonic_feedforward.hpp"
#include "control/linear_bs3.hpp"
#include "control/mrc_design.hpp"
#include "control/state_space.hpp"
#include "support/alloc_counter.hpp"

namespace nc = nanomrac::control;

TEST(HarmonicFeedforward, CancelsAPeriodicDisturbanceBehindWm) {
  // Loop stand-in: y = Wm (r + ff) + d, d = odd harmonics of 50 Hz; e = y - Wm r.
  const nc::DesignSpec spec = nc::DesignSpec::paper();
  const nc::TransferFunction wm = nc::reference_model(spec).Wm();
  const nc::StateSpace ss = nc::realize(wm);
  const double h = 1.0 / spec.fs;
  const nc::LinearBs3 step(ss.A, ss.B, h);
  Eigen::VectorXd x = Eigen::VectorXd::Zero(ss.order());  // Wm driven by ff only (linearity)
  nc::HarmonicFeedforward ff(50.0, 4, 20.0, wm, h);
  auto d = [](double t) {
    return 0.10 * std::sin(2 * M_PI * 50 * t + 0.3) + 0.05 * std::sin(2 * M_PI * 150 * t - 1.0) +
           0.02 * std::sin(2 * M_PI * 350 * t + 2.0);
  };
  double e = 0.0, early = 0.0, late = 0.0;
  for (int k = 0; k < 40000; ++k) {
    const double t = k * h;
    e = ss.C.row(0).dot(x) + d(t);
    const double c = ff.step(e);
    step.step(x, &c);
    if (k < 2000) early = std::max(early, std::abs(e));
    if (k >= 36000) late = std::max(late, std::abs(e));
  }
  EXPECT_GT(early, 0.1);
  EXPECT_LT(late, 1e-3 * early) << "residual " << late;
}

TEST(HarmonicFeedforward, StepAllocatesNothingAndRejectsBadValues) {
  const nc::TransferFunction wm = nc::reference_model(nc::DesignSpec::paper()).Wm();
  nc::HarmonicFeedforward ff(50.0, 8, 20.0, wm, 1.0 / 40000.0);
  double acc = 0.0;
  {
    nanomrac::testing::ScopedAllocCount count;
    for (int k = 0; k < 10000; ++k) acc += ff.step(std::sin(k * 0.01));
    EXPECT_EQ(count.count(), 0u);
  }
  EXPECT_TRUE(std::isfinite(acc));
  EXPECT_THROW(nc::HarmonicFeedforward(0.0, 8, 20.0, wm, 2.5e-5), std::invalid_argument);
  EXPECT_THROW(nc::HarmonicFeedforward(50.0, 0, 20.0, wm, 2.5e-5), std::invalid_argument);
  EXPECT_THROW(nc::HarmonicFeedforward(50.0, 8, -1.0, wm, 2.5e-5), std::invalid_argument);
  EXPECT_THROW(nc::HarmonicFeedforward(50.0, 8, 20.0, wm, 2.5e-5, 2), std::invalid_argument);
  EXPECT_THROW(nc::HarmonicFeedforward(5000.0, 8, 20.0, wm, 2.5e-5), std::invalid_argument);  // 75 kHz > Nyquist
}

// A harmonic where the reference model passes under 1 % is refused, naming it and how many
// harmonics the line rate allows: Wm is the 7th-order Butterworth at 900 Hz, |Wm(f)| =
// 1 / sqrt(1 + (f / 900)^14): 0.028 at 1500 Hz (100 Hz x 15: taken), 0.0078 at 1800 Hz (200 Hz
// x 9: refused, 4 harmonics allowed).
TEST(HarmonicFeedforward, AHarmonicBeyondTheReferenceModelsBandIsRefused) {
  const nc::TransferFunction wm = nc::reference_model(nc::DesignSpec::paper()).Wm();
  const double h = 1.0 / 40000.0;
  auto butterworth = [](double f) { return 1.0 / std::sqrt(1.0 + std::pow(f / 900.0, 14)); };
  EXPECT_NEAR(std::abs(wm.at_hz(1500.0)), butterworth(1500.0), 1e-9);
  EXPECT_GT(butterworth(1500.0), nc::HarmonicFeedforward::kMinWm);
  EXPECT_LT(butterworth(1800.0), nc::HarmonicFeedforward::kMinWm);
  EXPECT_NO_THROW(nc::HarmonicFeedforward(100.0, 8, 20.0, wm, h));
  EXPECT_NO_THROW(nc::HarmonicFeedforward(200.0, 4, 20.0, wm, h));
  try {
    nc::HarmonicFeedforward(200.0, 8, 20.0, wm, h);
    ADD_FAILURE() << "200 Hz with 8 harmonics was taken";
  } catch (const std::invalid_argument& e) {
    const std::string m = e.what();
    EXPECT_NE(m.find("harmonic 9 (1800 Hz)"), std::string::npos) << m;
    EXPECT_NE(m.find("4 harmonic(s) from harmonic 1 at 200 Hz"), std::string::npos) << m;
  }
}
