#pragma once
// Real polynomials in one variable, stored by ascending powers: p(s) = c[0] + c[1] s + ... .
//
// Configure-time type (it allocates). Control-law and estimator code on the RT path use
// the fixed-size realisations built from these at design time.
//
// Raw plant and filter coefficients at these frequencies span ~45 orders of magnitude
// (the coefficient of s^k scales like omega^(n-k)); use scaled() to work in
// s_bar = s / omega_n, where coefficients are O(1).

#include <complex>
#include <initializer_list>
#include <utility>
#include <vector>

#include <Eigen/Core>

namespace nanomrac::control {

using Complex = std::complex<double>;

class Polynomial {
 public:
  /// The zero polynomial (degree -1).
  Polynomial() = default;
  /// From ascending coefficients; exact trailing zeros are dropped.
  explicit Polynomial(Eigen::VectorXd ascending);
  Polynomial(std::initializer_list<double> ascending);

  static Polynomial constant(double c);
  /// c * s^k.
  static Polynomial monomial(int k, double c = 1.0);
  /// From descending coefficients (MATLAB order).
  static Polynomial from_descending(const std::vector<double>& descending);
  /// prod (s - r_i); complex roots must come in conjugate pairs (imaginary residue is
  /// discarded after the product).
  static Polynomial from_roots(const std::vector<Complex>& roots);

  /// Degree; -1 for the zero polynomial.
  [[nodiscard]] int degree() const { return static_cast<int>(c_.size()) - 1; }
  /// Coefficient of s^k (0 outside the stored range).
  [[nodiscard]] double coeff(int k) const;
  [[nodiscard]] double leading() const { return c_.size() ? c_[c_.size() - 1] : 0.0; }
  [[nodiscard]] const Eigen::VectorXd& ascending() const { return c_; }
  [[nodiscard]] std::vector<double> descending() const;

  /// Horner evaluation.
  [[nodiscard]] Complex operator()(Complex s) const;
  [[nodiscard]] double operator()(double s) const;

  /// q(s_bar) = p(omega_n * s_bar): coefficient k multiplied by omega_n^k.
  [[nodiscard]] Polynomial scaled(double omega_n) const;
  /// p / leading(); throws std::domain_error for the zero polynomial.
  [[nodiscard]] Polynomial monic() const;
  [[nodiscard]] Polynomial derivative() const;
  /// Roots as eigenvalues of the companion matrix, computed on the polynomial rescaled
  /// to unit geometric-mean root radius (so raw, badly scaled inputs are fine). Zero
  /// roots are factored out exactly.
  [[nodiscard]] std::vector<Complex> roots() const;

  /// Euclidean division: a = q b + r, deg r < deg b. Throws for b = 0.
  static std::pair<Polynomial, Polynomial> divide(const Polynomial& a, const Polynomial& b);

  friend Polynomial operator+(const Polynomial& a, const Polynomial& b);
  friend Polynomial operator-(const Polynomial& a, const Polynomial& b);
  friend Polynomial operator*(const Polynomial& a, const Polynomial& b);
  friend Polynomial operator*(double k, const Polynomial& a);
  friend Polynomial operator-(const Polynomial& a) { return -1.0 * a; }

 private:
  void trim();
  Eigen::VectorXd c_;
};

/// p^k for k >= 0.
Polynomial pow(const Polynomial& p, int k);

}  // namespace nanomrac::control
