#pragma once
// The estimator of one run as mrac-estimator runs it on the loop's samples, and as
// `mrac replay` runs it on a recording's: one implementation, so that a replay with the
// recorded settings reproduces the recorded estimates exactly.
//   per sample k (u_k: DAC written at k, y_k: ADC at k):  Estimator::step(u_{k-1}, y_k)
//   mapping slots on the absolute schedule (k + 1) % N == 0, sequence (k + 1) / N,
//   theta_c valid from k + D (the services' valid_from);
//   a run joined under way (first k > 0) publishes nothing for 1 s of samples (warm-up);
//   an out-of-bounds estimate at a slot (estimation::out_of_bounds: the adaptation
//   diverged) is not published: the estimator restarts from the run's initial estimate
//   and is quiet for the warm-up; a gap in k is counted and skipped.
// Pure (no I/O, no clocks); allocates only when it restarts. Not RT-critical (the
// estimator is soft real time).
#include <cstdint>
#include <memory>
#include <string>

#include "estimation/estimator.hpp"

namespace nanomrac::estimation {

class RunEstimator {
 public:
  struct Step {
    bool joined = false;     // the run's first sample came at k > 0: quiet until quiet_until()
    bool gap = false;        // k was not expected_before
    bool restarted = false;  // out of bounds at this slot: re-initialised, nothing to publish
    bool publish = false;    // a slot: publish theta_c() and estimate() with sequence (k + 1) / N
    bool mapped = false;     // the estimator mapped theta_c() from p at this sample and it passed
                             // SylvesterMapper::check (EstimatorConfig::check_tolerance)
    std::uint64_t expected_before = 0;
    control::PlantParameters p;  // the estimate at a slot (published or out of bounds)
  };

  /// p0: the run's initial estimate; adapt: false = frozen from the start; map_every: N;
  /// theta_delay: D (samples). Throws std::invalid_argument like Estimator.
  RunEstimator(const EstimatorConfig& cfg, const control::PlantParameters& p0, bool adapt, std::uint64_t map_every,
               std::uint64_t theta_delay);

  Step sample(std::uint64_t k, double u, double y);

  void set_adapting(bool on);
  /// Back to the run's initial estimate (the filters too), adaptation as set.
  void reset();

  [[nodiscard]] const Estimator& estimator() const noexcept { return *est_; }
  [[nodiscard]] std::uint64_t sequence(std::uint64_t k) const noexcept { return (k + 1) / n_; }
  [[nodiscard]] std::uint64_t valid_from(std::uint64_t k) const noexcept { return k + d_; }
  [[nodiscard]] std::uint64_t map_every() const noexcept { return n_; }
  [[nodiscard]] std::uint64_t theta_delay() const noexcept { return d_; }
  [[nodiscard]] std::uint64_t gaps() const noexcept { return gaps_; }
  [[nodiscard]] std::uint64_t processed() const noexcept { return processed_; }
  [[nodiscard]] std::uint64_t restarts() const noexcept { return restarts_; }
  [[nodiscard]] std::uint64_t quiet_until() const noexcept { return quiet_until_; }
  [[nodiscard]] std::uint64_t warmup() const noexcept { return warmup_; }
  [[nodiscard]] bool adapting() const noexcept { return adapting_; }

 private:
  EstimatorConfig cfg_;
  control::PlantParameters p0_;
  std::unique_ptr<Estimator> est_;
  std::uint64_t n_, d_, warmup_;
  std::uint64_t expected_ = 0, gaps_ = 0, processed_ = 0, quiet_until_ = 0, restarts_ = 0;
  double u_prev_ = 0.0;
  bool first_ = true, adapting_;
};

/// The one text of a restart (the estimator service's status and log, `mrac sim`):
/// "estimate [b0, a1, a0] out of bounds at sample k: re-initialised from the run's
/// initial estimate".
std::string describe_restart(const RunEstimator::Step& s, std::uint64_t k);

}  // namespace nanomrac::estimation
