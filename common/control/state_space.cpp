#include "control/state_space.hpp"

#include <cmath>
#include <stdexcept>
#include <string>

#include <Eigen/Dense>
#include <Eigen/Eigenvalues>

namespace nanomrac::control {

Complex StateSpace::response(Complex s) const {
  const Eigen::Index n = A.rows();
  Eigen::MatrixXcd M = -A.cast<Complex>();
  M.diagonal().array() += s;
  const Eigen::VectorXcd x = M.partialPivLu().solve(B.cast<Complex>().col(0));
  (void)n;
  return (C.cast<Complex>().row(0) * x)(0) + D;
}

std::vector<Complex> StateSpace::eigenvalues() const {
  Eigen::EigenSolver<Eigen::MatrixXd> es(A, false);
  if (es.info() != Eigen::Success) throw std::runtime_error("StateSpace::eigenvalues: solver failed");
  std::vector<Complex> out;
  for (Eigen::Index i = 0; i < es.eigenvalues().size(); ++i) out.push_back(es.eigenvalues()[i]);
  return out;
}

StateSpace realize(const TransferFunction& h) {
  const Polynomial den = h.den();
  const int n = den.degree();
  if (h.num().degree() > n) throw std::invalid_argument("realize: improper transfer function");
  const double an = den.leading();
  StateSpace ss;
  ss.A = Eigen::MatrixXd::Zero(n, n);
  ss.B = Eigen::MatrixXd::Zero(n, 1);
  ss.C = Eigen::MatrixXd::Zero(1, n);
  // Controllable canonical form in s_bar: x_k' = x_{k+1}, x_{n-1}' = u - sum a_k x_k.
  const double d = h.num().coeff(n) / an;
  for (int k = 0; k + 1 < n; ++k) ss.A(k, k + 1) = 1.0;
  for (int k = 0; k < n; ++k) {
    ss.A(n - 1, k) = -den.coeff(k) / an;
    ss.C(0, k) = h.num().coeff(k) / an - d * den.coeff(k) / an;
  }
  if (n > 0) ss.B(n - 1, 0) = 1.0;
  ss.D = d;
  ss.A *= h.omega_n();
  ss.B *= h.omega_n();
  return ss;
}

StateSpace realize_second_order(double b0, double a1, double a0) {
  if (!(a0 > 0.0)) throw std::invalid_argument("realize_second_order: a0 must be > 0, got " + std::to_string(a0));
  const double w0 = std::sqrt(a0);
  StateSpace ss;
  ss.A = Eigen::MatrixXd(2, 2);
  ss.A << 0.0, w0, -w0, -a1;
  ss.B = Eigen::MatrixXd(2, 1);
  ss.B << 0.0, b0 / w0;
  ss.C = Eigen::MatrixXd(1, 2);
  ss.C << 1.0, 0.0;
  ss.D = 0.0;
  return ss;
}

StateSpace integrator() {
  StateSpace ss;
  ss.A = Eigen::MatrixXd::Zero(1, 1);
  ss.B = Eigen::MatrixXd::Ones(1, 1);
  ss.C = Eigen::MatrixXd::Ones(1, 1);
  return ss;
}

StateSpace series(const StateSpace& g1, const StateSpace& g2) {
  const Eigen::Index n1 = g1.A.rows(), n2 = g2.A.rows();
  StateSpace ss;
  ss.A = Eigen::MatrixXd::Zero(n1 + n2, n1 + n2);
  ss.A.topLeftCorner(n1, n1) = g1.A;
  ss.A.bottomRightCorner(n2, n2) = g2.A;
  ss.A.bottomLeftCorner(n2, n1) = g2.B * g1.C;
  ss.B = Eigen::MatrixXd(n1 + n2, 1);
  ss.B.topRows(n1) = g1.B;
  ss.B.bottomRows(n2) = g2.B * g1.D;
  ss.C = Eigen::MatrixXd(1, n1 + n2);
  ss.C.leftCols(n1) = g2.D * g1.C;
  ss.C.rightCols(n2) = g2.C;
  ss.D = g2.D * g1.D;
  return ss;
}

}  // namespace nanomrac::control
