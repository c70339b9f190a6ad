#pragma once
// Continuous-time state-space models x' = A x + B u, y = C x + D u (SISO), real time t
// in seconds, realised with scaled states so that entries of A are O(omega), never
// O(omega^k). Configure-time type (allocates).

#include <vector>

#include <Eigen/Core>

#include "control/transfer_function.hpp"

namespace nanomrac::control {

struct StateSpace {
  Eigen::MatrixXd A;
  Eigen::MatrixXd B;  // n x 1
  Eigen::MatrixXd C;  // 1 x n
  double D = 0.0;

  [[nodiscard]] int order() const { return static_cast<int>(A.rows()); }
  /// C (sI - A)^-1 B + D.
  [[nodiscard]] Complex response(Complex s) const;
  [[nodiscard]] std::vector<Complex> eigenvalues() const;
};

/// Controllable canonical form of H in the scaled variable s_bar = s / omega_n, mapped
/// to real time: A = omega_n * A_bar, B = omega_n * b_bar. Requires a proper H
/// (deg num <= deg den).
StateSpace realize(const TransferFunction& h);

/// b0 / (s^2 + a1 s + a0) with states [y, y'/omega0], omega0 = sqrt(a0) (a0 > 0).
StateSpace realize_second_order(double b0, double a1, double a0);

/// 1/s with state = output.
StateSpace integrator();

/// y = second(first(u)).
StateSpace series(const StateSpace& first, const StateSpace& second);

}  // namespace nanomrac::control
