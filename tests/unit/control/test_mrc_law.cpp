#include <algorithm>
#include <cmath>
#include <cstdio>
#include <numbers>

#include <Eigen/Core>
#include <gtest/gtest.h>

#include "control/bs3.hpp"
#include "control/mrc_design.hpp"
#include "control/mrc_law.hpp"
#include "control/plant_model.hpp"
#include "control/state_space.hpp"
#include "support/alloc_counter.hpp"

namespace nc = nanomrac::control;
constexpr double kTwoPi = 2.0 * std::numbers::pi;

namespace {

// 50 Hz triangle of amplitude a (um), the paper's reference.
double triangle(double t, double a = 3.0, double f = 50.0) {
  const double ph = t * f - std::floor(t * f);
  return a * (ph < 0.25 ? 4.0 * ph : ph < 0.75 ? 2.0 - 4.0 * ph : 4.0 * ph - 4.0);
}

struct Fixture {
  nc::DesignSpec spec = nc::DesignSpec::paper();
  nc::PlantParameters plant = nc::table1::kWithPayload;
  nc::MrcDesign design = nc::design_mrc(plant, spec);
  nc::ScaledTheta theta = nc::to_scaled(design.theta, design.omega_n);
  nc::OutputFilter filter = nc::OutputFilter::from_spec(spec);
  double h = 1.0 / spec.fs;
  // Wr -> Gm -> Wa (the law owns the integrator).
  nc::StateSpace stage = [&] {
    const double wc2 = spec.omega_c * spec.omega_c;
    const nc::StateSpace f = nc::realize_second_order(wc2, std::sqrt(2.0) * spec.omega_c, wc2);
    return nc::series(nc::series(f, nc::realize_second_order(plant.b0, plant.a1, plant.a0)), f);
  }();
  nc::StateSpace wm = nc::realize(nc::reference_model(spec).Wm());
};

template <typename F>
void rkp_step(nc::Bs3<Eigen::VectorXd>& rk, F& f, double h, Eigen::VectorXd& x) {
  rk.step(f, 0.0, h, x);
}

}  // namespace

TEST(MrcLaw, JointContinuousLoopTracksReferenceModelToRoundOff) {
  // The law's own continuous dynamics (MrcLaw::derivative) integrated jointly with the
  // exact linear plant and with Wm by BS3: RK methods commute with similarity and
  // respect the Kalman decomposition, so with the exact theta_c the error y_p - y_m is
  // zero up to round-off, at any step size.
  Fixture fx;
  nc::MrcLaw law(fx.filter, fx.h, &fx.theta);
  const int nl = nc::kMrcStates, np = fx.stage.order(), nm = fx.wm.order();
  Eigen::VectorXd x = Eigen::VectorXd::Zero(nl + np + nm);
  nc::Bs3<Eigen::VectorXd> rk(x);
  nc::MrcState xl, dxl;
  auto f = [&](double t, const Eigen::VectorXd& s, Eigen::VectorXd& ds) {
    const double r = triangle(t);
    xl = s.head(nl);
    const double y = (fx.stage.C * s.segment(nl, np))(0);
    law.derivative(xl, r, y, dxl);
    ds.head(nl) = dxl;
    ds.segment(nl, np) = fx.stage.A * s.segment(nl, np) + fx.stage.B.col(0) * s[nl - 1];
    ds.tail(nm) = fx.wm.A * s.tail(nm) + fx.wm.B.col(0) * r;
  };
  double worst = 0.0, ym_max = 0.0;
  for (int k = 0; k < 4000; ++k) {  // 0.1 s = 5 periods
    rk.step(f, k * fx.h, fx.h, x);
    const double yp = (fx.stage.C * x.segment(nl, np))(0);
    const double ym = (fx.wm.C * x.tail(nm))(0);
    worst = std::max(worst, std::abs(yp - ym));
    ym_max = std::max(ym_max, std::abs(ym));
  }
  EXPECT_GT(ym_max, 2.5);
  EXPECT_LT(worst / ym_max, 1e-11) << "max |y_p - y_m| = " << worst << " um";
  std::printf("joint continuous loop: max |y_p - y_m| = %.3g um\n", worst);
}

TEST(MrcLaw, SampledLoopWithZeroOrderHoldTracksClosely) {
  // The law as it runs on a DAQ: y sampled and held, the DAC held over each sample
  // (plant integrated with a fine step). Tracking is then limited by the sample-and-hold
  // delay, not by round-off; the bound documents what a 40 kHz loop achieves.
  Fixture fx;
  nc::MrcLaw law(fx.filter, fx.h, &fx.theta);
  const int np = fx.stage.order(), nm = fx.wm.order();
  Eigen::VectorXd xp = Eigen::VectorXd::Zero(np), xm = Eigen::VectorXd::Zero(nm);
  nc::Bs3<Eigen::VectorXd> rkp(xp), rkm(xm);
  double u_dac = 0.0, r = 0.0;
  auto fp = [&](double, const Eigen::VectorXd& s, Eigen::VectorXd& ds) { ds = fx.stage.A * s + fx.stage.B.col(0) * u_dac; };
  auto fm = [&](double, const Eigen::VectorXd& s, Eigen::VectorXd& ds) { ds = fx.wm.A * s + fx.wm.B.col(0) * r; };
  constexpr int kSub = 10;
  double worst = 0.0, ym_max = 0.0;
  for (int k = 0; k < 8000; ++k) {
    r = triangle(k * fx.h);
    const double y = (fx.stage.C * xp)(0);
    const double ym = (fx.wm.C * xm)(0);
    if (k > 4000) {
      worst = std::max(worst, std::abs(y - ym));
      ym_max = std::max(ym_max, std::abs(ym));
    }
    u_dac = law.step(r, y);
    for (int j = 0; j < kSub; ++j) rkp.step(fp, 0.0, fx.h / kSub, xp);
    rkm.step(fm, 0.0, fx.h, xm);
  }
  EXPECT_GT(ym_max, 2.5);
  EXPECT_LT(worst / ym_max, 0.02) << "max |y_p - y_m| = " << worst << " um";
  std::printf("sampled 40 kHz loop: max |y_p - y_m| = %.4g um (%.3g of max |y_m|)\n", worst, worst / ym_max);
}

TEST(MrcLaw, StepAndParameterSwapAllocateNothing) {
  Fixture fx;
  const nc::ScaledTheta other = nc::to_scaled(nc::design_mrc(nc::table1::kWithoutPayload, fx.spec).theta,
                                              fx.design.omega_n);
  nc::MrcLaw law(fx.filter, fx.h, &fx.theta);
  double acc = 0.0;
  nanomrac::testing::ScopedAllocCount count;
  for (int k = 0; k < 20000; ++k) {
    if (k == 10000) law.set_theta(&other);
    acc += law.step(triangle(k * fx.h), 0.1 * std::sin(k * 1e-3));
  }
  EXPECT_EQ(count.count(), 0u);
  EXPECT_TRUE(std::isfinite(acc));
}

TEST(MrcLaw, ThetaSwapLeavesFilterStatesUntouched) {
  Fixture fx;
  const nc::ScaledTheta other = nc::to_scaled(nc::design_mrc(nc::table1::kWithoutPayload, fx.spec).theta,
                                              fx.design.omega_n);
  nc::MrcLaw law(fx.filter, fx.h, &fx.theta);
  for (int k = 0; k < 100; ++k) (void)law.step(triangle(k * fx.h), 0.0);
  const nc::MrcState before = law.state();
  law.set_theta(&other);
  EXPECT_EQ(law.state(), before);
  EXPECT_EQ(law.theta(), &other);
}

TEST(MrcLaw, RejectsBadConstruction) {
  Fixture fx;
  EXPECT_THROW(nc::MrcLaw(fx.filter, 0.0, &fx.theta), std::invalid_argument);
  EXPECT_THROW(nc::MrcLaw(fx.filter, fx.h, nullptr), std::invalid_argument);
}

TEST(MrcLaw, AntiWindupRecoversFromDacSaturation) {
  // A 20 um step needs ~190 V from a stage with b0/a0 = 0.106 um/V; the DAC stops at
  // 100 V. After 0.2 s at the limit the reference drops to 5 um: the paper's law has
  // wound its integrator up and stays saturated for a third of a second; with
  // conditional integration it leaves the limit at once.
  Fixture fx;
  auto recovery = [&](bool anti_windup) {
    nc::MrcLaw law(fx.filter, fx.h, &fx.theta);
    law.set_output_limits(-100.0, 100.0, anti_windup);
    const int np = fx.stage.order();
    Eigen::VectorXd xp = Eigen::VectorXd::Zero(np);
    nc::Bs3<Eigen::VectorXd> rk(xp);
    double u_dac = 0.0;
    auto fp = [&](double, const Eigen::VectorXd& s, Eigen::VectorXd& ds) { ds = fx.stage.A * s + fx.stage.B.col(0) * u_dac; };
    int settled = -1;
    for (int k = 0; k < 40000; ++k) {
      const double r = k < 8000 ? 20.0 : 5.0;
      const double y = (fx.stage.C * xp)(0);
      u_dac = law.step(r, y);
      EXPECT_LE(std::abs(u_dac), 100.0);
      for (int j = 0; j < 4; ++j) rkp_step(rk, fp, fx.h / 4, xp);
      if (k >= 8000 && std::abs(y - 5.0) > 0.05) settled = k - 8000;
    }
    return settled * fx.h;
  };
  const double without = recovery(false), with = recovery(true);
  EXPECT_GT(without, 0.2);
  EXPECT_LT(with, 0.01);
}
