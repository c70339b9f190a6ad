#pragma once
// Bogacki–Shampine RK3 for a linear system x' = A x + B v(t), folded into matrices.
//
// One BS3 step is linear in x and in the input values it sees at its stage times
// t, t + h/2, t + 3h/4. With the input given as an interpolation over the step through
// `taps` samples (1: zero-order hold; 2: linear, v0 at the start and v1 at the end;
// 3: quadratic through v_{-1}, v0, v1 at t - h, t, t + h; 4: cubic through v_{-2}, v_{-1},
// v0, v1 at t - 2h ... t + h), the step is
//     x+ = Phi x + sum_j Gamma_j v_j,
// and Phi, Gamma_j are obtained by running the BS3 formulas themselves on unit vectors
// at construction. So step() is exactly BS3 (up to round-off) at the cost of one
// matrix-vector product. Sub-steps (n per sample, input interpolated within the sample)
// are folded in the same way.
//
// Configure-time construction (allocates); step() never allocates: RT-safe.

#include <Eigen/Core>

#include "control/state_space.hpp"

namespace nanomrac::control {

enum class InputHold { kZero = 1, kLinear = 2, kQuadratic = 3, kCubic = 4 };

class LinearBs3 {
 public:
  /// A (n x n), B (n x m) in real time; h the sample period (s); substeps >= 1.
  LinearBs3(const Eigen::MatrixXd& A, const Eigen::MatrixXd& B, double h, InputHold hold = InputHold::kZero,
            int substeps = 1);

  [[nodiscard]] int states() const noexcept { return static_cast<int>(Phi_.rows()); }
  [[nodiscard]] int inputs() const noexcept { return m_; }
  [[nodiscard]] int taps() const noexcept { return taps_; }

  /// x <- Phi x + sum_j Gamma_j v_j; `v` holds taps() x inputs() values, tap-major:
  /// v[j * inputs() + i] is input i at tap j (taps ordered oldest first).
  void step(Eigen::Ref<Eigen::VectorXd> x, const double* v) const noexcept;

  [[nodiscard]] const Eigen::MatrixXd& Phi() const noexcept { return Phi_; }
  [[nodiscard]] const Eigen::MatrixXd& Gamma() const noexcept { return Gamma_; }

 private:
  int m_;
  int taps_;
  Eigen::MatrixXd Phi_;
  Eigen::MatrixXd Gamma_;  // n x (taps * m)
  // [Phi | Gamma] (column-major) and a product kernel chosen at construction: fixed-size
  // Eigen products for the sizes nanomrac uses (the general GEMV kernel has too much
  // overhead at n ~ 10), a plain loop otherwise.
  Eigen::MatrixXd M_;
  mutable Eigen::VectorXd z_;    // [x; v]
  mutable Eigen::VectorXd out_;
  using Kernel = void (*)(const double* M, const double* z, double* out, Eigen::Index n, Eigen::Index cols);
  Kernel kernel_ = nullptr;
};

}  // namespace nanomrac::control
