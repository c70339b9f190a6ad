#include "twin/hysteresis.hpp"

#include <algorithm>
#include <cmath>
#include <stdexcept>
#include <string>

namespace nanomrac::twin {

void validate(const HysteresisParams& p) {
  if (p.plays < 0 || p.plays > kMaxPlays)
    throw std::invalid_argument("hysteresis plays = " + std::to_string(p.plays) + " is out of range [0, " +
                                std::to_string(kMaxPlays) + "]");
  if (!(p.r_max_v > 0.0) || !std::isfinite(p.r_max_v))
    throw std::invalid_argument("hysteresis r_max = " + std::to_string(p.r_max_v) + " V must be finite and > 0");
  if (!(p.density >= 0.0) || !std::isfinite(p.density))
    throw std::invalid_argument("hysteresis density = " + std::to_string(p.density) + " /V must be finite and >= 0");
  if (p.creep_terms < 0 || p.creep_terms > kMaxCreep)
    throw std::invalid_argument("creep terms = " + std::to_string(p.creep_terms) + " is out of range [0, " +
                                std::to_string(kMaxCreep) + "]");
  for (int j = 0; j < p.creep_terms; ++j)
    if (!(p.creep_tau_s[j] > 0.0) || !(p.creep_weight[j] >= 0.0))
      throw std::invalid_argument("creep term " + std::to_string(j) + ": tau must be > 0 and weight >= 0");
}

PiezoHysteresis::PiezoHysteresis(const HysteresisParams& p, double h) : n_(p.plays), nc_(p.creep_terms) {
  validate(p);
  const double dr = p.r_max_v / std::max(1, n_);
  for (int i = 0; i < n_; ++i) {
    r_[i] = (i + 0.5) * dr;
    w_[i] = p.density * dr;
  }
  for (int j = 0; j < nc_; ++j) {
    cw_[j] = p.creep_weight[j];
    decay_[j] = std::exp(-h / p.creep_tau_s[j]);
  }
}

double PiezoHysteresis::update(double u) noexcept {
  double d = 0.0;
  for (int i = 0; i < n_; ++i) {
    state_[i] = std::max(u - r_[i], std::min(u + r_[i], state_[i]));
    d += w_[i] * state_[i];
  }
  for (int j = 0; j < nc_; ++j) {
    cstate_[j] = decay_[j] * cstate_[j] + (1.0 - decay_[j]) * u;
    d += cw_[j] * cstate_[j];
  }
  return d;
}

double PiezoHysteresis::describing_gain(double a) const noexcept {
  double g = 1.0;
  for (int i = 0; i < n_; ++i)
    if (r_[i] < a) g += w_[i] * (1.0 - r_[i] / a);
  return g;
}

void PiezoHysteresis::reset() noexcept {
  state_.fill(0.0);
  cstate_.fill(0.0);
}

}  // namespace nanomrac::twin
