#include "estimation/run_estimator.hpp"

#include <cmath>
#include <cstdio>
#include <stdexcept>
#include <string>

namespace nanomrac::estimation {

RunEstimator::RunEstimator(const EstimatorConfig& cfg, const control::PlantParameters& p0, bool adapt,
                           std::uint64_t map_every, std::uint64_t theta_delay)
    : cfg_(cfg),
      p0_(p0),
      est_(std::make_unique<Estimator>(cfg, p0)),
      n_(map_every),
      d_(theta_delay),
      warmup_(static_cast<std::uint64_t>(std::llround(1.0 * cfg.spec.fs))),
      adapting_(adapt) {
  if (n_ == 0)
    throw std::invalid_argument("estimator.map_every = 0 is out of range [1, " + std::to_string(kMaxMapEvery) + "]");
  est_->set_adapting(adapting_);
}

RunEstimator::Step RunEstimator::sample(std::uint64_t k, double u, double y) {
  Step s;
  s.expected_before = expected_;
  if (first_) {
    first_ = false;
    if (k != 0) {
      // Joining a run under way: the filters start from zero against signals that are
      // not; their transient would give wild estimates. Publish nothing for a while.
      quiet_until_ = k + warmup_;
      s.joined = true;
    }
  } else if (k != expected_) {
    ++gaps_;
    s.gap = true;
  }
  expected_ = k + 1;
  ++processed_;
  s.mapped = est_->step(u_prev_, y).accepted;
  u_prev_ = u;
  if ((k + 1) % n_ != 0 || k < quiet_until_) return s;
  s.p = est_->estimate();
  if (out_of_bounds(s.p)) {
    ++restarts_;
    est_ = std::make_unique<Estimator>(cfg_, p0_);
    est_->set_adapting(adapting_);
    quiet_until_ = k + warmup_;
    s.restarted = true;
    return s;
  }
  s.publish = true;
  return s;
}

void RunEstimator::set_adapting(bool on) {
  adapting_ = on;
  est_->set_adapting(on);
}

void RunEstimator::reset() {
  est_ = std::make_unique<Estimator>(cfg_, p0_);
  est_->set_adapting(adapting_);
}

std::string describe_restart(const RunEstimator::Step& s, std::uint64_t k) {
  char buf[160];
  std::snprintf(buf, sizeof buf, "estimate [%.4g, %.4g, %.4g] out of bounds at sample %llu", s.p.b0, s.p.a1, s.p.a0,
                static_cast<unsigned long long>(k));
  return std::string(buf) + ": re-initialised from the run's initial estimate";
}

}  // namespace nanomrac::estimation
