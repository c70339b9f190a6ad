#include <cmath>

#include <Eigen/Core>
#include <gtest/gtest.h>

#include "control/bs3.hpp"
#include "support/alloc_counter.hpp"

namespace nc = nanomrac::control;

namespace {
// x' = -x + sin(t), x(0) = 1: x(t) = 1.5 e^-t + (sin t - cos t)/2.
double linear_error(double h) {
  Eigen::Matrix<double, 1, 1> x;
  x << 1.0;
  nc::Bs3<Eigen::Matrix<double, 1, 1>> rk(x);
  auto f = [](double t, const Eigen::Matrix<double, 1, 1>& y, Eigen::Matrix<double, 1, 1>& dy) {
    dy[0] = -y[0] + std::sin(t);
  };
  const int n = static_cast<int>(std::lround(2.0 / h));
  for (int k = 0; k < n; ++k) rk.step(f, k * h, h, x);
  const double t = n * h;
  return std::abs(x[0] - (1.5 * std::exp(-t) + 0.5 * (std::sin(t) - std::cos(t))));
}

// Nonlinear: x' = x^2, x(0) = 0.5: x(t) = 1 / (2 - t), integrated to t = 1.
double nonlinear_error(double h) {
  Eigen::VectorXd x(1);
  x << 0.5;
  nc::Bs3<Eigen::VectorXd> rk(x);
  auto f = [](double, const Eigen::VectorXd& y, Eigen::VectorXd& dy) { dy[0] = y[0] * y[0]; };
  const int n = static_cast<int>(std::lround(1.0 / h));
  for (int k = 0; k < n; ++k) rk.step(f, k * h, h, x);
  return std::abs(x[0] - 1.0);
}
}  // namespace

TEST(Bs3, ThirdOrderOnLinearOde) {
  double prev = linear_error(0.02);
  for (double h : {0.01, 0.005, 0.0025}) {
    const double e = linear_error(h);
    EXPECT_NEAR(prev / e, 8.0, 0.6) << "h = " << h;
    prev = e;
  }
  EXPECT_LT(linear_error(0.0025), 1e-8);
}

TEST(Bs3, ThirdOrderOnNonlinearOde) {
  double prev = nonlinear_error(0.02);
  for (double h : {0.01, 0.005, 0.0025}) {
    const double e = nonlinear_error(h);
    EXPECT_NEAR(prev / e, 8.0, 0.8) << "h = " << h;
    prev = e;
  }
}

TEST(Bs3, ExactForCubicPolynomialSolutions) {
  // x' = 3 t^2 has x = t^3: a third-order method integrates it exactly.
  double x = 0.0;
  nc::Bs3<double> rk(0.0);
  auto f = [](double t, const double&, double& dx) { dx = 3.0 * t * t; };
  for (int k = 0; k < 10; ++k) rk.step(f, 0.1 * k, 0.1, x);
  EXPECT_NEAR(x, 1.0, 1e-14);
}

TEST(Bs3, StepDoesNotAllocateForDynamicStates) {
  Eigen::VectorXd x = Eigen::VectorXd::Ones(20);
  nc::Bs3<Eigen::VectorXd> rk(x);
  auto f = [](double, const Eigen::VectorXd& y, Eigen::VectorXd& dy) { dy = -y; };
  nanomrac::testing::ScopedAllocCount count;
  for (int k = 0; k < 1000; ++k) rk.step(f, 0.0, 1e-3, x);
  EXPECT_EQ(count.count(), 0u);
  EXPECT_NEAR(x[0], std::exp(-1.0), 1e-9);
}
