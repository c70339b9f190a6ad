#include "control/butterworth.hpp"

#include <cmath>
#include <numbers>
#include <stdexcept>
#include <string>

namespace nanomrac::control {

namespace {
void check_order(int n) {
  if (n < 1 || n > 20) throw std::invalid_argument("Butterworth order must be in [1, 20], got " + std::to_string(n));
}
void check_positive(const char* what, double v) {
  if (!(v > 0.0) || !std::isfinite(v))
    throw std::invalid_argument(std::string(what) + " must be finite and > 0, got " + std::to_string(v));
}
}  // namespace

std::vector<Complex> butterworth_poles(int n, double radius) {
  check_order(n);
  check_positive("Butterworth radius", radius);
  std::vector<Complex> p;
  for (int k = 0; k < n; ++k) {
    const double angle = std::numbers::pi / 2.0 + (2.0 * k + 1.0) * std::numbers::pi / (2.0 * n);
    p.push_back(std::polar(radius, angle));
  }
  return p;
}

Polynomial butterworth_polynomial(int n, double radius) {
  // Built at unit radius (well conditioned), then scaled: B(s) = r^n B1(s / r).
  const Polynomial unit = Polynomial::from_roots(butterworth_poles(n, 1.0));
  return std::pow(radius, n) * unit.scaled(1.0 / radius);
}

TransferFunction butterworth_lowpass(int n, double omega_c) {
  check_positive("Butterworth cut-off", omega_c);
  return TransferFunction(Polynomial{1.0}, Polynomial::from_roots(butterworth_poles(n, 1.0)), omega_c);
}

TransferFunction butterworth_bandpass(int n, double f_lo_hz, double f_hi_hz) {
  check_positive("band-pass lower edge (Hz)", f_lo_hz);
  if (!(f_hi_hz > f_lo_hz) || !std::isfinite(f_hi_hz))
    throw std::invalid_argument("band-pass upper edge must be finite and above the lower edge " +
                                std::to_string(f_lo_hz) + " Hz, got " + std::to_string(f_hi_hz));
  const double w_lo = 2.0 * std::numbers::pi * f_lo_hz, w_hi = 2.0 * std::numbers::pi * f_hi_hz;
  const double w0 = std::sqrt(w_lo * w_hi);
  const double bw = (w_hi - w_lo) / w0;  // bandwidth in s_bar = s / w0
  const Polynomial proto = Polynomial::from_roots(butterworth_poles(n, 1.0));
  // In s_bar: p = (s_bar^2 + 1) / (bw s_bar); P(p) (bw s_bar)^n = sum a_k (s_bar^2+1)^k (bw s_bar)^(n-k).
  const Polynomial quad{1.0, 0.0, 1.0};
  const Polynomial lin{0.0, bw};
  Polynomial den;
  for (int k = 0; k <= n; ++k) den = den + proto.coeff(k) * (pow(quad, k) * pow(lin, n - k));
  return TransferFunction(pow(lin, n), den, w0);
}

}  // namespace nanomrac::control
