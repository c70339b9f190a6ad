#include "estimation/estimator.hpp"

#include <cmath>
#include <stdexcept>
#include <string>

namespace nanomrac::estimation {

void validate(const EstimatorConfig& c) {
  control::validate(c.spec);
  validate(c.prefilter, c.spec.fs);
  validate(c.law);
  if (c.map_every < 1 || c.map_every > kMaxMapEvery)
    throw std::invalid_argument("estimator.map_every = " + std::to_string(c.map_every) + " is out of range [1, " +
                                std::to_string(kMaxMapEvery) + "] (samples between mappings)");
  if (!(c.check_tolerance > 0.0)) throw std::invalid_argument("check tolerance must be > 0");
}

bool out_of_bounds(const control::PlantParameters& p) noexcept {
  const control::PlantParameters nominal = control::table1::kWithoutPayload;
  return !std::isfinite(p.b0) || !std::isfinite(p.a1) || !std::isfinite(p.a0) || std::abs(p.b0) > 1e3 * nominal.b0 ||
         std::abs(p.a0) > 1e3 * nominal.a0 || std::abs(p.a1) > 1e6;
}

Estimator::Estimator(const EstimatorConfig& c, const control::PlantParameters& theta0)
    : cfg_((validate(c), c)),
      reg_filter_(prefilter_tf(c.prefilter, c.spec.omega_n()), c.spec.omega_c, c.spec.fs),
      law_(c.law, 1.0 / c.spec.fs, Eigen::Vector3d(theta0.b0, theta0.a1, theta0.a0)),
      mapper_(c.spec) {
  const StepResult r = try_map(theta0, good_);
  if (!r.accepted)
    throw std::invalid_argument(std::string("initial estimate gives no usable theta_c: ") +
                                (r.map != control::MapStatus::kOk ? control::to_string(r.map) : control::to_string(r.check)));
}

Estimator::StepResult Estimator::try_map(const control::PlantParameters& p, control::ThetaC& out) noexcept {
  StepResult r;
  r.mapped = true;
  r.map = mapper_.map(p, out);
  if (r.map != control::MapStatus::kOk) {
    r.check = control::ThetaCheck::kNonFinite;
    return r;
  }
  r.check = mapper_.check(p, out, cfg_.check_tolerance);
  r.accepted = r.check == control::ThetaCheck::kOk;
  return r;
}

const char* Estimator::last_refusal_reason() const noexcept {
  return last_map_failure_ != control::MapStatus::kOk ? control::to_string(last_map_failure_)
                                                       : control::to_string(last_refusal_);
}

Estimator::StepResult Estimator::step(double u_prev, double y) noexcept {
  reg_ = reg_filter_.step(u_prev, y);
  law_.step(reg_.phi, reg_.z);
  ++k_;
  StepResult r;
  if (k_ % static_cast<std::uint64_t>(cfg_.map_every) == 0) {
    r = try_map(law_.plant(), candidate_);
    if (r.accepted) {
      good_ = candidate_;
      ++seq_;
    } else {
      ++refusals_;
      last_map_failure_ = r.map;
      last_refusal_ = r.map != control::MapStatus::kOk ? control::ThetaCheck::kNonFinite : r.check;
    }
  }
  return r;
}

}  // namespace nanomrac::estimation
