#include "control/linear_bs3.hpp"

#include <array>
#include <stdexcept>
#include <string>

#include "control/bs3.hpp"

namespace nanomrac::control {

namespace {
// Interpolation weights of tap j at normalised time c in [0, 1] of the step.
double weight(InputHold hold, int j, double c) {
  switch (hold) {
    case InputHold::kZero: return 1.0;
    case InputHold::kLinear: return j == 0 ? 1.0 - c : c;
    case InputHold::kCubic: {
      // Lagrange through nodes -2, -1, 0, 1.
      if (j == 0) return -c * (c - 1.0) * (c + 1.0) / 6.0;
      if (j == 1) return c * (c + 2.0) * (c - 1.0) / 2.0;
      if (j == 2) return -(c + 2.0) * (c + 1.0) * (c - 1.0) / 2.0;
      return c * (c + 2.0) * (c + 1.0) / 6.0;
    }
    case InputHold::kQuadratic: {
      // Lagrange through nodes -1, 0, 1.
      if (j == 0) return 0.5 * c * (c - 1.0);
      if (j == 1) return (1.0 - c) * (1.0 + c);
      return 0.5 * c * (c + 1.0);
    }
  }
  return 0.0;
}

void generic_kernel(const double* m, const double* z, double* out, Eigen::Index n, Eigen::Index cols) {
  for (Eigen::Index i = 0; i < n; ++i) out[i] = 0.0;
  for (Eigen::Index j = 0; j < cols; ++j)
    for (Eigen::Index i = 0; i < n; ++i) out[i] += m[j * n + i] * z[j];
}

template <int N, int C>
void fixed_kernel(const double* m, const double* z, double* out, Eigen::Index, Eigen::Index) {
  Eigen::Map<Eigen::Matrix<double, N, 1>>(out).noalias() =
      Eigen::Map<const Eigen::Matrix<double, N, C>>(m) * Eigen::Map<const Eigen::Matrix<double, C, 1>>(z);
}

template <int N, int C>
bool pick(Eigen::Index n, Eigen::Index cols, void (*&k)(const double*, const double*, double*, Eigen::Index, Eigen::Index)) {
  if (n != N || cols != C) return false;
  k = &fixed_kernel<N, C>;
  return true;
}
}  // namespace

LinearBs3::LinearBs3(const Eigen::MatrixXd& A, const Eigen::MatrixXd& B, double h, InputHold hold, int substeps)
    : m_(static_cast<int>(B.cols())), taps_(static_cast<int>(hold)) {
  const Eigen::Index n = A.rows();
  if (A.cols() != n || B.rows() != n) throw std::invalid_argument("LinearBs3: A must be n x n and B n x m");
  if (!(h > 0.0)) throw std::invalid_argument("LinearBs3: h must be > 0, got " + std::to_string(h));
  if (substeps < 1) throw std::invalid_argument("LinearBs3: substeps must be >= 1, got " + std::to_string(substeps));
  const int ncols = taps_ * m_;
  // Column k of [Phi, Gamma] = the BS3 sample map applied to unit vector k of (x, v).
  Phi_.resize(n, n);
  Gamma_.resize(n, ncols);
  const double hs = h / substeps;
  Bs3<Eigen::VectorXd> rk(Eigen::VectorXd::Zero(n));
  for (int col = 0; col < n + ncols; ++col) {
    Eigen::VectorXd x = Eigen::VectorXd::Zero(n);
    Eigen::VectorXd v = Eigen::VectorXd::Zero(ncols);
    if (col < n) x[col] = 1.0;
    else v[col - n] = 1.0;
    for (int s = 0; s < substeps; ++s) {
      const double t0 = static_cast<double>(s) / substeps;  // normalised time within the sample
      auto f = [&](double t, const Eigen::VectorXd& xx, Eigen::VectorXd& dx) {
        const double c = t0 + t / h;
        dx = A * xx;
        for (int j = 0; j < taps_; ++j) {
          const double w = weight(hold, j, c);
          for (int i = 0; i < m_; ++i) dx += B.col(i) * (w * v[j * m_ + i]);
        }
      };
      rk.step(f, 0.0, hs, x);
    }
    if (col < n) Phi_.col(col) = x;
    else Gamma_.col(col - n) = x;
  }
  M_.resize(n, n + ncols);
  M_.leftCols(n) = Phi_;
  M_.rightCols(ncols) = Gamma_;
  z_.resize(n + ncols);
  out_.resize(n);
  // Sizes used by the stack: Wm (7, +1), the default pre-filter's y bank (8, +4 cubic
  // taps), the twin (10, +2), the default u bank (12, +1).
  const Eigen::Index c = n + ncols;
  if (!(pick<7, 8>(n, c, kernel_) || pick<8, 12>(n, c, kernel_) || pick<10, 12>(n, c, kernel_) ||
        pick<12, 13>(n, c, kernel_) || pick<2, 3>(n, c, kernel_) || pick<3, 4>(n, c, kernel_)))
    kernel_ = &generic_kernel;
}

void LinearBs3::step(Eigen::Ref<Eigen::VectorXd> x, const double* v) const noexcept {
  const Eigen::Index n = x.size(), cols = M_.cols();
  double* z = z_.data();
  for (Eigen::Index j = 0; j < n; ++j) z[j] = x[j];
  for (Eigen::Index j = n; j < cols; ++j) z[j] = v[j - n];
  double* out = out_.data();
  kernel_(M_.data(), z, out, n, cols);
  for (Eigen::Index i = 0; i < n; ++i) x[i] = out[i];
}

}  // namespace nanomrac::control
