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
