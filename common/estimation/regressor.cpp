#include "estimation/regressor.hpp"

#include <cmath>
#include <stdexcept>

#include "control/plant_model.hpp"
#include "control/state_space.hpp"

namespace nanomrac::estimation {

namespace {
// Output row and feedthrough of num(s_bar)/den(s_bar) on the controllable canonical
// state of den (see control::realize), for a proper num.
void canonical_output(const control::Polynomial& num, const control::Polynomial& den, Eigen::RowVectorXd& C, double& D) {
  const int n = den.degree();
  if (num.degree() > n) throw std::invalid_argument("regressor filter is improper: relative degree of Wp below 2");
  const double an = den.leading();
  D = num.coeff(n) / an;
  C.resize(n);
  for (int k = 0; k < n; ++k) C[k] = num.coeff(k) / an - D * den.coeff(k) / an;
}
}  // namespace

RegressorFilter::RegressorFilter(const control::TransferFunction& Wp, double omega_c, double fs, int substeps)
    : ubank_([&] {
        const control::TransferFunction wa = control::filter_tf(omega_c, Wp.omega_n());
        const control::StateSpace ss = control::realize(wa * wa * Wp);
        return control::LinearBs3(ss.A, ss.B, 1.0 / fs, control::InputHold::kZero, substeps);
      }()),
      ybank_([&] {
        const control::StateSpace ss = control::realize(Wp);
        return control::LinearBs3(ss.A, ss.B, 1.0 / fs, control::InputHold::kCubic, substeps);
      }()) {
  if (Wp.relative_degree() < 2)
    throw std::invalid_argument("pre-filter relative degree " + std::to_string(Wp.relative_degree()) +
                                " is too low: s^2 Wp must be proper (need >= 2)");
  const double wn = Wp.omega_n();
  const control::TransferFunction wa = control::filter_tf(omega_c, wn);
  const control::TransferFunction hu = wa * wa * Wp;
  double du = 0.0;
  canonical_output(hu.num(), hu.den(), cu_, du);
  const control::Polynomial s1{0.0, 1.0};
  canonical_output(Wp.num(), Wp.den(), cy0_, dy0_);
  canonical_output(s1 * Wp.num(), Wp.den(), cy1_, dy1_);
  canonical_output(s1 * s1 * Wp.num(), Wp.den(), cy2_, dy2_);
  // s = omega_n s_bar
  cy1_ *= wn;
  dy1_ *= wn;
  cy2_ *= wn * wn;
  dy2_ *= wn * wn;
  xu_ = Eigen::VectorXd::Zero(ubank_.states());
  xy_ = Eigen::VectorXd::Zero(ybank_.states());
}

Regression RegressorFilter::step(double u_prev, double y) noexcept {
  ubank_.step(xu_, &u_prev);
  const double taps[4] = {y_hist_[0], y_hist_[1], y_hist_[2], y};
  ybank_.step(xy_, taps);
  y_hist_[0] = y_hist_[1];
  y_hist_[1] = y_hist_[2];
  y_hist_[2] = y;
  Regression r;
  r.phi[0] = cu_.dot(xu_);
  r.phi[1] = -(cy1_.dot(xy_) + dy1_ * y);
  r.phi[2] = -(cy0_.dot(xy_) + dy0_ * y);
  r.z = cy2_.dot(xy_) + dy2_ * y;
  return r;
}

void RegressorFilter::reset() noexcept {
  xu_.setZero();
  xy_.setZero();
  y_hist_[0] = y_hist_[1] = y_hist_[2] = 0.0;
}

}  // namespace nanomrac::estimation
