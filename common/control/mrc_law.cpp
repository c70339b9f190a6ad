#include "control/mrc_law.hpp"

#include <algorithm>
#include <cmath>
#include <stdexcept>
#include <string>

namespace nanomrac::control {

OutputFilter OutputFilter::from_spec(const DesignSpec& spec) {
  const ReferenceModel m = reference_model(spec);
  OutputFilter f;
  for (int k = 0; k < kThetaSize; ++k) f.lambda_bar[k] = m.Lambda_bar.coeff(k);
  f.omega_n = m.omega_n;
  return f;
}

MrcLaw::MrcLaw(const OutputFilter& filter, double h, const ScaledTheta* theta)
    : filter_(filter), h_(h), theta_(theta) {
  if (!(h > 0.0) || !std::isfinite(h)) throw std::invalid_argument("MrcLaw: step h must be > 0, got " + std::to_string(h));
  if (theta == nullptr) throw std::invalid_argument("MrcLaw: theta must not be null");
}

double MrcLaw::u(const MrcState& x, double r, double y) const noexcept {
  const ScaledTheta& t = *theta_;
  return t.theta1_bar.dot(x.segment<kThetaSize>(0)) + t.theta2_bar.dot(x.segment<kThetaSize>(kThetaSize)) +
         t.theta3 * y + t.c0 * r;
}

void MrcLaw::derivative(const MrcState& x, double r, double y, MrcState& dx) const noexcept {
  double uu = u(x, r, y);
  if (anti_windup_) {
    const double ud = x[kMrcStates - 1];
    if ((ud >= hi_ && uu > 0.0) || (ud <= lo_ && uu < 0.0)) uu = 0.0;
  }
  const double wn = filter_.omega_n;
  // z_k' = wn z_{k+1};  z_5' = wn (v - sum lambda_k z_k)
  double acc_u = 0.0, acc_y = 0.0;
  for (int k = 0; k < kThetaSize; ++k) {
    acc_u += filter_.lambda_bar[k] * x[k];
    acc_y += filter_.lambda_bar[k] * x[kThetaSize + k];
  }
  for (int k = 0; k + 1 < kThetaSize; ++k) {
    dx[k] = wn * x[k + 1];
    dx[kThetaSize + k] = wn * x[kThetaSize + k + 1];
  }
  dx[kThetaSize - 1] = wn * (uu - acc_u);
  dx[2 * kThetaSize - 1] = wn * (y - acc_y);
  dx[kMrcStates - 1] = uu;
}

double MrcLaw::step(double r, double y) noexcept {
  bs3_.step([&](double, const MrcState& x, MrcState& dx) noexcept { derivative(x, r, y, dx); }, 0.0, h_, x_);
  if (anti_windup_) x_[kMrcStates - 1] = std::min(hi_, std::max(lo_, x_[kMrcStates - 1]));
  return output();
}

double MrcLaw::output() const noexcept {
  return std::min(hi_, std::max(lo_, x_[kMrcStates - 1]));
}

}  // namespace nanomrac::control
