#include <cmath>
#include <numbers>

#include <gtest/gtest.h>

#include "control/butterworth.hpp"

namespace nc = nanomrac::control;
constexpr double kPi = std::numbers::pi;

TEST(Butterworth, PoleRadiusAndAngles) {
  for (int n : {1, 2, 6, 7}) {
    const double radius = 2.0 * kPi * 900.0;
    const auto poles = nc::butterworth_poles(n, radius);
    ASSERT_EQ(static_cast<int>(poles.size()), n);
    for (int k = 0; k < n; ++k) {
      EXPECT_NEAR(std::abs(poles[k]) / radius, 1.0, 1e-14);
      const double want = kPi / 2.0 + (2.0 * k + 1.0) * kPi / (2.0 * n);
      EXPECT_NEAR(std::arg(poles[k]) < 0 ? std::arg(poles[k]) + 2 * kPi : std::arg(poles[k]), want, 1e-12);
      EXPECT_LT(poles[k].real(), 0.0);
    }
    // Adjacent poles are pi/n apart.
    for (int k = 1; k < n; ++k) EXPECT_NEAR(std::arg(poles[k] / poles[k - 1]), kPi / n, 1e-12);
  }
}

TEST(Butterworth, PolynomialHasTheRoots) {
  const double radius = 2.0 * kPi * 900.0;
  const nc::Polynomial p = nc::butterworth_polynomial(6, radius);
  EXPECT_EQ(p.degree(), 6);
  EXPECT_DOUBLE_EQ(p.leading(), 1.0);
  EXPECT_NEAR(p.coeff(0) / std::pow(radius, 6), 1.0, 1e-12);  // product of roots
  for (const auto& r : p.roots()) EXPECT_NEAR(std::abs(r) / radius, 1.0, 1e-10);
}

TEST(Butterworth, LowpassCutoffAndFlatness) {
  const double wc = 2.0 * kPi * 900.0;
  const nc::TransferFunction h = nc::butterworth_lowpass(7, wc);
  EXPECT_NEAR(h.dc_gain(), 1.0, 1e-14);
  EXPECT_NEAR(std::abs(h.at_hz(900.0)), 1.0 / std::sqrt(2.0), 1e-13);
  // |H|^2 = 1 / (1 + (w/wc)^(2n)) exactly.
  for (double f : {10.0, 450.0, 1800.0, 9000.0})
    EXPECT_NEAR(std::abs(h.at_hz(f)), 1.0 / std::sqrt(1.0 + std::pow(f / 900.0, 14)), 1e-12);
}

TEST(Butterworth, BandpassCentreAndEdges) {
  for (int n : {2, 3}) {
    const nc::TransferFunction h = nc::butterworth_bandpass(n, 475.0, 900.0);
    EXPECT_EQ(h.den().degree(), 2 * n);
    EXPECT_EQ(h.relative_degree(), n);
    const double f0 = std::sqrt(475.0 * 900.0);
    EXPECT_NEAR(std::abs(h.at_hz(f0)), 1.0, 1e-12);
    EXPECT_NEAR(std::arg(h.at_hz(f0)), 0.0, 1e-12);
    EXPECT_NEAR(std::abs(h.at_hz(475.0)), 1.0 / std::sqrt(2.0), 1e-12);
    EXPECT_NEAR(std::abs(h.at_hz(900.0)), 1.0 / std::sqrt(2.0), 1e-12);
    EXPECT_LT(std::abs(h.at_hz(50.0)), 1e-2);
  }
  // Narrow band around a 50 Hz fundamental (W2 of the pre-filter).
  const nc::TransferFunction w2 = nc::butterworth_bandpass(2, 40.0, 60.0);
  EXPECT_NEAR(std::abs(w2.at_hz(40.0)), 1.0 / std::sqrt(2.0), 1e-10);
  EXPECT_NEAR(std::abs(w2.at_hz(60.0)), 1.0 / std::sqrt(2.0), 1e-10);
}

TEST(Butterworth, BadInputNamesTheValue) {
  EXPECT_THROW(nc::butterworth_poles(0, 1.0), std::invalid_argument);
  EXPECT_THROW(nc::butterworth_poles(3, -1.0), std::invalid_argument);
  try {
    nc::butterworth_bandpass(2, 900.0, 475.0);
    FAIL();
  } catch (const std::invalid_argument& e) {
    EXPECT_NE(std::string(e.what()).find("475"), std::string::npos) << e.what();
  }
}
