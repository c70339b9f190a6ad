#pragma once
// Rational transfer functions H(s) = N(s_bar) / D(s_bar), s_bar = s / omega_n.
//
// The polynomials are kept in the frequency-scaled variable s_bar so that their
// coefficients are O(1) whatever the physical frequencies; omega_n (rad/s) is part of
// the object. Configure-time type (allocates).

#include <vector>

#include "control/polynomial.hpp"

namespace nanomrac::control {

class TransferFunction {
 public:
  TransferFunction() = default;
  /// H(s) = num(s/omega_n) / den(s/omega_n). Throws if den is zero or omega_n <= 0.
  TransferFunction(Polynomial num_scaled, Polynomial den_scaled, double omega_n);
  /// From raw coefficients in s (ascending); rescales internally to omega_n.
  static TransferFunction from_raw(const Polynomial& num, const Polynomial& den, double omega_n);

  [[nodiscard]] const Polynomial& num() const { return num_; }
  [[nodiscard]] const Polynomial& den() const { return den_; }
  [[nodiscard]] double omega_n() const { return omega_n_; }
  [[nodiscard]] int relative_degree() const { return den_.degree() - num_.degree(); }

  /// H(s) at complex s (rad/s).
  [[nodiscard]] Complex operator()(Complex s) const;
  /// H(j 2 pi f).
  [[nodiscard]] Complex at_hz(double f_hz) const;
  [[nodiscard]] double dc_gain() const { return num_.coeff(0) / den_.coeff(0); }
  /// Group delay at DC (s): -d arg H(jw)/dw at w = 0 = (d1/d0 - n1/n0) / omega_n, the lag of
  /// the output behind a ramp input in steady state. Throws if H(0) is 0 or infinite.
  [[nodiscard]] double dc_group_delay() const;
  /// Same H expressed in s / omega_new.
  [[nodiscard]] TransferFunction rescaled(double omega_new) const;
  /// Raw polynomials in s (may be badly scaled; for display and tests).
  [[nodiscard]] Polynomial raw_num() const { return num_.scaled(1.0 / omega_n_); }
  [[nodiscard]] Polynomial raw_den() const { return den_.scaled(1.0 / omega_n_); }
  [[nodiscard]] std::vector<Complex> poles() const;
  [[nodiscard]] std::vector<Complex> zeros() const;

  friend TransferFunction operator*(const TransferFunction& a, const TransferFunction& b);
  friend TransferFunction operator+(const TransferFunction& a, const TransferFunction& b);
  friend TransferFunction operator*(double k, const TransferFunction& a);

 private:
  Polynomial num_{1.0};
  Polynomial den_{1.0};
  double omega_n_ = 1.0;
};

/// Frequency response at the given frequencies (Hz).
std::vector<Complex> frequency_response(const TransferFunction& h, const std::vector<double>& f_hz);

/// n log-spaced frequencies from f_lo to f_hi (Hz), both included.
std::vector<double> log_space(double f_lo, double f_hi, int n);

}  // namespace nanomrac::control
