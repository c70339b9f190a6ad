#include "control/polynomial.hpp"

#include <algorithm>
#include <cmath>
#include <stdexcept>
#include <string>

#include <Eigen/Eigenvalues>

namespace nanomrac::control {

Polynomial::Polynomial(Eigen::VectorXd ascending) : c_(std::move(ascending)) { trim(); }

Polynomial::Polynomial(std::initializer_list<double> ascending)
    : c_(static_cast<Eigen::Index>(ascending.size())) {
  Eigen::Index i = 0;
  for (double v : ascending) c_[i++] = v;
  trim();
}

void Polynomial::trim() {
  Eigen::Index n = c_.size();
  while (n > 0 && c_[n - 1] == 0.0) --n;
  c_.conservativeResize(n);
}

Polynomial Polynomial::constant(double c) { return Polynomial{c}; }

Polynomial Polynomial::monomial(int k, double c) {
  if (k < 0) throw std::invalid_argument("Polynomial::monomial: negative power " + std::to_string(k));
  Eigen::VectorXd v = Eigen::VectorXd::Zero(k + 1);
  v[k] = c;
  return Polynomial(std::move(v));
}

Polynomial Polynomial::from_descending(const std::vector<double>& d) {
  Eigen::VectorXd v(static_cast<Eigen::Index>(d.size()));
  for (std::size_t i = 0; i < d.size(); ++i) v[static_cast<Eigen::Index>(d.size() - 1 - i)] = d[i];
  return Polynomial(std::move(v));
}

Polynomial Polynomial::from_roots(const std::vector<Complex>& roots) {
  std::vector<Complex> c{Complex(1.0)};
  for (const Complex& r : roots) {
    std::vector<Complex> next(c.size() + 1, Complex(0.0));
    for (std::size_t i = 0; i < c.size(); ++i) {
      next[i + 1] += c[i];
      next[i] -= r * c[i];
    }
    c = std::move(next);
  }
  Eigen::VectorXd v(static_cast<Eigen::Index>(c.size()));
  for (std::size_t i = 0; i < c.size(); ++i) v[static_cast<Eigen::Index>(i)] = c[i].real();
  return Polynomial(std::move(v));
}

double Polynomial::coeff(int k) const {
  return (k >= 0 && k < c_.size()) ? c_[k] : 0.0;
}

std::vector<double> Polynomial::descending() const {
  std::vector<double> d(static_cast<std::size_t>(c_.size()));
  for (Eigen::Index i = 0; i < c_.size(); ++i) d[static_cast<std::size_t>(c_.size() - 1 - i)] = c_[i];
  return d;
}

Complex Polynomial::operator()(Complex s) const {
  Complex acc(0.0);
  for (Eigen::Index i = c_.size() - 1; i >= 0; --i) acc = acc * s + c_[i];
  return acc;
}

double Polynomial::operator()(double s) const {
  double acc = 0.0;
  for (Eigen::Index i = c_.size() - 1; i >= 0; --i) acc = acc * s + c_[i];
  return acc;
}

Polynomial Polynomial::scaled(double omega_n) const {
  Eigen::VectorXd v = c_;
  double w = 1.0;
  for (Eigen::Index i = 0; i < v.size(); ++i) {
    v[i] *= w;
    w *= omega_n;
  }
  return Polynomial(std::move(v));
}

Polynomial Polynomial::monic() const {
  if (c_.size() == 0) throw std::domain_error("Polynomial::monic: zero polynomial");
  return Polynomial(Eigen::VectorXd(c_ / leading()));
}

Polynomial Polynomial::derivative() const {
  if (c_.size() <= 1) return Polynomial();
  Eigen::VectorXd v(c_.size() - 1);
  for (Eigen::Index i = 1; i < c_.size(); ++i) v[i - 1] = static_cast<double>(i) * c_[i];
  return Polynomial(std::move(v));
}

std::vector<Complex> Polynomial::roots() const {
  std::vector<Complex> out;
  if (degree() <= 0) return out;
  Eigen::Index z = 0;
  while (c_[z] == 0.0) ++z;  // exact zero roots
  for (Eigen::Index i = 0; i < z; ++i) out.emplace_back(0.0);
  const Eigen::Index n = c_.size() - 1 - z;
  if (n == 0) return out;
  // Rescale to unit geometric-mean root radius: |c0/cn|^(1/n).
  const double rho = std::pow(std::abs(c_[z] / c_[c_.size() - 1]), 1.0 / static_cast<double>(n));
  Eigen::VectorXd q(n + 1);
  double w = 1.0;
  for (Eigen::Index i = 0; i <= n; ++i) {
    q[i] = c_[z + i] * w;
    w *= rho;
  }
  q /= q[n];
  Eigen::MatrixXd companion = Eigen::MatrixXd::Zero(n, n);
  for (Eigen::Index i = 1; i < n; ++i) companion(i, i - 1) = 1.0;
  for (Eigen::Index i = 0; i < n; ++i) companion(i, n - 1) = -q[i];
  Eigen::EigenSolver<Eigen::MatrixXd> es(companion, false);
  if (es.info() != Eigen::Success) throw std::runtime_error("Polynomial::roots: eigenvalue solver failed");
  for (Eigen::Index i = 0; i < n; ++i) out.push_back(es.eigenvalues()[i] * rho);
  return out;
}

std::pair<Polynomial, Polynomial> Polynomial::divide(const Polynomial& a, const Polynomial& b) {
  if (b.degree() < 0) throw std::domain_error("Polynomial::divide: division by the zero polynomial");
  if (a.degree() < b.degree()) return {Polynomial(), a};
  Eigen::VectorXd r = a.c_;
  const int nb = b.degree();
  Eigen::VectorXd q = Eigen::VectorXd::Zero(a.degree() - nb + 1);
  for (int k = a.degree() - nb; k >= 0; --k) {
    const double f = r[k + nb] / b.leading();
    q[k] = f;
    for (int j = 0; j <= nb; ++j) r[k + j] -= f * b.c_[j];
    r[k + nb] = 0.0;
  }
  return {Polynomial(std::move(q)), Polynomial(std::move(r))};
}

Polynomial operator+(const Polynomial& a, const Polynomial& b) {
  const Eigen::Index n = std::max(a.c_.size(), b.c_.size());
  Eigen::VectorXd v = Eigen::VectorXd::Zero(n);
  v.head(a.c_.size()) += a.c_;
  v.head(b.c_.size()) += b.c_;
  return Polynomial(std::move(v));
}

Polynomial operator-(const Polynomial& a, const Polynomial& b) { return a + (-1.0) * b; }

Polynomial operator*(const Polynomial& a, const Polynomial& b) {
  if (a.c_.size() == 0 || b.c_.size() == 0) return Polynomial();
  Eigen::VectorXd v = Eigen::VectorXd::Zero(a.c_.size() + b.c_.size() - 1);
  for (Eigen::Index i = 0; i < a.c_.size(); ++i)
    for (Eigen::Index j = 0; j < b.c_.size(); ++j) v[i + j] += a.c_[i] * b.c_[j];
  return Polynomial(std::move(v));
}

Polynomial operator*(double k, const Polynomial& a) { return Polynomial(Eigen::VectorXd(k * a.c_)); }

Polynomial pow(const Polynomial& p, int k) {
  if (k < 0) throw std::invalid_argument("pow(Polynomial): negative exponent " + std::to_string(k));
  Polynomial out = Polynomial::constant(1.0);
  for (int i = 0; i < k; ++i) out = out * p;
  return out;
}

}  // namespace nanomrac::control
