#include <algorithm>
#include <cmath>

#include <gtest/gtest.h>

#include "control/polynomial.hpp"
#include "support/alloc_counter.hpp"

namespace nc = nanomrac::control;

TEST(AllocCounter, SeesOperatorNewAndEigen) {
  std::size_t seen = 0;
  {
    nanomrac::testing::ScopedAllocCount count;
    std::vector<int> v(1000, 7);  // operator new
    Eigen::VectorXd e = Eigen::VectorXd::Constant(1000, 2.0);  // Eigen's aligned_malloc
    seen = count.count();
    EXPECT_EQ(v[999] + e[999], 9.0);
  }
  EXPECT_GE(seen, 2u);
}

TEST(Polynomial, ProductSumAndEvaluation) {
  const nc::Polynomial a{1.0, 2.0};       // 1 + 2s
  const nc::Polynomial b{-1.0, 0.0, 3.0};  // -1 + 3s^2
  const nc::Polynomial p = a * b;         // -1 - 2s + 3s^2 + 6s^3
  ASSERT_EQ(p.degree(), 3);
  EXPECT_DOUBLE_EQ(p.coeff(0), -1.0);
  EXPECT_DOUBLE_EQ(p.coeff(1), -2.0);
  EXPECT_DOUBLE_EQ(p.coeff(2), 3.0);
  EXPECT_DOUBLE_EQ(p.coeff(3), 6.0);
  const nc::Complex s(0.3, -1.7);
  EXPECT_NEAR(std::abs(p(s) - a(s) * b(s)), 0.0, 1e-12);
  EXPECT_NEAR(std::abs((a + b)(s) - (a(s) + b(s))), 0.0, 1e-12);
  EXPECT_EQ((a - a).degree(), -1);  // exact cancellation trims to zero
  EXPECT_EQ(p.descending(), (std::vector<double>{6.0, 3.0, -2.0, -1.0}));
}

TEST(Polynomial, RootsRoundTripAcrossScales) {
  // Roots from 1e-1 to 1e5 rad/s, as in the design plant (and a zero root).
  const std::vector<nc::Complex> r{{0.0, 0.0}, {-0.1, 0.0}, {-300.0, 4000.0}, {-300.0, -4000.0}, {-7e4, 0.0}};
  const nc::Polynomial p = nc::Polynomial::from_roots(r);
  std::vector<nc::Complex> got = p.roots();
  ASSERT_EQ(got.size(), r.size());
  for (const auto& want : r) {
    double best = 1e300;
    for (const auto& g : got) best = std::min(best, std::abs(g - want) / std::max(1.0, std::abs(want)));
    EXPECT_LT(best, 1e-9) << "root " << want.real() << "+" << want.imag() << "j";
  }
}

TEST(Polynomial, ScaledIsSubstitution) {
  const nc::Polynomial p{2.0, -1.0, 0.5, 4.0};
  const double wn = 1234.5;
  const nc::Complex sb(0.2, 0.9);
  EXPECT_NEAR(std::abs(p.scaled(wn)(sb) - p(wn * sb)) / std::abs(p(wn * sb)), 0.0, 1e-14);
}

TEST(Polynomial, DivisionReconstructs) {
  const nc::Polynomial a{3.0, -2.0, 0.0, 1.0, 5.0, 2.0};
  const nc::Polynomial b{1.0, 1.0, 2.0};
  const auto [q, r] = nc::Polynomial::divide(a, b);
  EXPECT_LT(r.degree(), b.degree());
  const nc::Polynomial back = q * b + r;
  for (int k = 0; k <= a.degree(); ++k) EXPECT_NEAR(back.coeff(k), a.coeff(k), 1e-12);
  EXPECT_THROW(nc::Polynomial::divide(a, nc::Polynomial()), std::domain_error);
}

TEST(Polynomial, DerivativeAndMonic) {
  const nc::Polynomial p{1.0, 2.0, 3.0};
  const nc::Polynomial d = p.derivative();
  EXPECT_DOUBLE_EQ(d.coeff(0), 2.0);
  EXPECT_DOUBLE_EQ(d.coeff(1), 6.0);
  EXPECT_DOUBLE_EQ(p.monic().leading(), 1.0);
  EXPECT_THROW(nc::Polynomial().monic(), std::domain_error);
}
