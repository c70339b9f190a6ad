#include "control/transfer_function.hpp"

#include <cmath>
#include <numbers>
#include <stdexcept>
#include <string>

namespace nanomrac::control {

TransferFunction::TransferFunction(Polynomial num_scaled, Polynomial den_scaled, double omega_n)
    : num_(std::move(num_scaled)), den_(std::move(den_scaled)), omega_n_(omega_n) {
  if (den_.degree() < 0) throw std::invalid_argument("TransferFunction: zero denominator");
  if (!(omega_n_ > 0.0) || !std::isfinite(omega_n_))
    throw std::invalid_argument("TransferFunction: omega_n must be finite and > 0, got " +
                                std::to_string(omega_n_));
}

TransferFunction TransferFunction::from_raw(const Polynomial& num, const Polynomial& den, double omega_n) {
  return TransferFunction(num.scaled(omega_n), den.scaled(omega_n), omega_n);
}

Complex TransferFunction::operator()(Complex s) const {
  const Complex sb = s / omega_n_;
  return num_(sb) / den_(sb);
}

Complex TransferFunction::at_hz(double f_hz) const {
  return (*this)(Complex(0.0, 2.0 * std::numbers::pi * f_hz));
}

double TransferFunction::dc_group_delay() const {
  if (num_.coeff(0) == 0.0 || den_.coeff(0) == 0.0)
    throw std::invalid_argument("dc_group_delay: H(0) is 0 or infinite (a zero or pole at s = 0)");
  return (den_.coeff(1) / den_.coeff(0) - num_.coeff(1) / num_.coeff(0)) / omega_n_;
}

TransferFunction TransferFunction::rescaled(double omega_new) const {
  const double k = omega_new / omega_n_;
  return TransferFunction(num_.scaled(k), den_.scaled(k), omega_new);
}

std::vector<Complex> TransferFunction::poles() const {
  std::vector<Complex> r = den_.roots();
  for (auto& p : r) p *= omega_n_;
  return r;
}

std::vector<Complex> TransferFunction::zeros() const {
  std::vector<Complex> r = num_.roots();
  for (auto& p : r) p *= omega_n_;
  return r;
}

TransferFunction operator*(const TransferFunction& a, const TransferFunction& b) {
  const TransferFunction bb = (a.omega_n_ == b.omega_n_) ? b : b.rescaled(a.omega_n_);
  return TransferFunction(a.num_ * bb.num_, a.den_ * bb.den_, a.omega_n_);
}

TransferFunction operator+(const TransferFunction& a, const TransferFunction& b) {
  const TransferFunction bb = (a.omega_n_ == b.omega_n_) ? b : b.rescaled(a.omega_n_);
  return TransferFunction(a.num_ * bb.den_ + bb.num_ * a.den_, a.den_ * bb.den_, a.omega_n_);
}

TransferFunction operator*(double k, const TransferFunction& a) {
  return TransferFunction(k * a.num_, a.den_, a.omega_n_);
}

std::vector<Complex> frequency_response(const TransferFunction& h, const std::vector<double>& f_hz) {
  std::vector<Complex> out;
  out.reserve(f_hz.size());
  for (double f : f_hz) out.push_back(h.at_hz(f));
  return out;
}

std::vector<double> log_space(double f_lo, double f_hi, int n) {
  if (!(f_lo > 0.0) || !(f_hi > f_lo) || n < 2)
    throw std::invalid_argument("log_space: need 0 < f_lo < f_hi and n >= 2");
  std::vector<double> f(static_cast<std::size_t>(n));
  const double a = std::log(f_lo), b = std::log(f_hi);
  for (int i = 0; i < n; ++i) f[static_cast<std::size_t>(i)] = std::exp(a + (b - a) * i / (n - 1));
  f.back() = f_hi;
  return f;
}

}  // namespace nanomrac::control
