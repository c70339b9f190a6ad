#include <cmath>
#include <random>

#include <Eigen/Dense>
#include <gtest/gtest.h>

#include "control/bs3.hpp"
#include "control/linear_bs3.hpp"
#include "control/mrc_design.hpp"
#include "control/polynomial.hpp"
#include "support/alloc_counter.hpp"

namespace nc = nanomrac::control;

TEST(LinearBs3, EqualsExplicitBs3WithInterpolatedInput) {
  Eigen::MatrixXd A(3, 3), B(3, 1);
  A << -10.0, 200.0, 0.0, -200.0, -5.0, 50.0, 0.0, -50.0, -1.0;
  B << 1.0, 0.0, 2.0;
  const double h = 1e-3;
  auto input = [](double t) { return std::sin(37.0 * t) + 0.3 * t * t; };
  for (auto hold : {nc::InputHold::kZero, nc::InputHold::kLinear, nc::InputHold::kQuadratic, nc::InputHold::kCubic}) {
    for (int sub : {1, 3}) {
      const nc::LinearBs3 lin(A, B, h, hold, sub);
      const int taps = lin.taps();
      Eigen::VectorXd x1 = Eigen::VectorXd::Zero(3), x2 = x1;
      nc::Bs3<Eigen::VectorXd> rk(x2);
      for (int k = 0; k < 50; ++k) {
        const double t0 = k * h;
        double v[4];
        for (int j = 0; j < taps; ++j) v[j] = input(t0 + (j - (taps - 2)) * h);  // nodes ..., t0, t0 + h
        if (taps == 1) v[0] = input(t0);
        lin.step(x1, v);
        // Reference: the same BS3 formulas with the interpolating polynomial of the taps.
        auto interp = [&](double c) {
          if (taps == 1) return v[0];
          double s = 0.0;
          for (int j = 0; j < taps; ++j) {
            const double nj = j - (taps - 2);
            double w = 1.0;
            for (int i = 0; i < taps; ++i)
              if (i != j) w *= (c - (i - (taps - 2))) / (nj - (i - (taps - 2)));
            s += w * v[j];
          }
          return s;
        };
        for (int s = 0; s < sub; ++s) {
          const double c0 = static_cast<double>(s) / sub;
          rk.step([&](double t, const Eigen::VectorXd& x, Eigen::VectorXd& dx) { dx = A * x + B.col(0) * interp(c0 + t / h); },
                  0.0, h / sub, x2);
        }
      }
      EXPECT_LT((x1 - x2).norm(), 1e-12 * std::max(1.0, x2.norm())) << "taps " << taps << " sub " << sub;
    }
  }
}

TEST(LinearBs3, StepAllocatesNothing) {
  const nc::LinearBs3 lin(Eigen::MatrixXd::Identity(8, 8) * -3.0, Eigen::MatrixXd::Ones(8, 2), 1e-3,
                          nc::InputHold::kLinear);
  Eigen::VectorXd x = Eigen::VectorXd::Ones(8);
  const double v[4] = {1.0, 2.0, 3.0, 4.0};
  nanomrac::testing::ScopedAllocCount count;
  for (int k = 0; k < 1000; ++k) lin.step(x, v);
  EXPECT_EQ(count.count(), 0u);
}

TEST(Hurwitz, AgreesWithRoots) {
  std::mt19937 gen(7);
  std::uniform_real_distribution<double> re(-3.0, 0.6), im(0.0, 3.0);
  int stable = 0, unstable = 0;
  for (int trial = 0; trial < 400; ++trial) {
    std::vector<nc::Complex> roots;
    bool want = true;
    for (int k = 0; k < 3; ++k) {
      const nc::Complex r(re(gen), im(gen));
      roots.push_back(r);
      roots.push_back(std::conj(r));
      want = want && r.real() < 0.0;
    }
    const double rr = re(gen);
    roots.push_back(rr);
    want = want && rr < 0.0;
    const nc::Polynomial p = nc::Polynomial::from_roots(roots);
    EXPECT_EQ(nc::hurwitz(p.ascending().data(), p.degree()), want) << trial;
    (want ? stable : unstable)++;
  }
  EXPECT_GT(stable, 20);
  EXPECT_GT(unstable, 20);
  const double marginal[3] = {1.0, 0.0, 1.0};  // s^2 + 1
  EXPECT_FALSE(nc::hurwitz(marginal, 2));
}

TEST(ThetaCheck, AcceptsTheDesignAndRefusesBadOnes) {
  const nc::DesignSpec spec = nc::DesignSpec::paper();
  const nc::PlantParameters p = nc::table1::kWithPayload;
  const nc::MrcDesign d = nc::design_mrc(p, spec);
  const nc::SylvesterMapper mapper(spec);
  EXPECT_EQ(mapper.check(p, d.theta), nc::ThetaCheck::kOk);
  nc::ThetaC nan = d.theta;
  nan.theta2[3] = NAN;
  EXPECT_EQ(mapper.check(p, nan), nc::ThetaCheck::kNonFinite);
  EXPECT_EQ(mapper.check({-p.b0, p.a1, p.a0}, d.theta), nc::ThetaCheck::kWrongGainSign);
  // theta_c of one plant checked against another: no longer Lambda Rm; here unstable.
  const nc::ThetaCheck other = mapper.check({5.0e6, 20.0, 60e6}, d.theta);
  EXPECT_NE(other, nc::ThetaCheck::kOk);
  nc::ThetaC off = d.theta;
  off.theta1[0] *= 1.001;
  EXPECT_NE(mapper.check(p, off), nc::ThetaCheck::kOk);
}
