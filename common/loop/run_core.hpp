#pragma once
// One sample of a run, whoever drives it: mrac-loop's RT thread (services/loop/RunEngine,
// over the DDS DAQ or the in-process twin) and the offline experiments (sim::run, over the
// in-process twin) run this same object, so that a run offline and a run through the
// services are one driver and one set of rules (docs/services.md, "One run driver"):
//   y_k = ADC;  [lockstep: wait for a due theta_c];  u_k = ClosedLoop::tick(k, y_k);
//   DAC = u_k;  the sample's u = what the DAC holds (Daq::held: the estimator's input);
//   the saturation flag;  the safety guard (guard.hpp) on y_k, y_m,k.
// Divergence, one policy: a non-finite signal or a guard trip ends the run in fault
// (DAC to safe_u); an estimate out of bounds restarts the estimator
// (estimation/run_estimator.hpp) and the loop runs on its last good theta_c.
// RT-safe: tick() never allocates, locks or logs (tested by malloc interposition); the
// counters are atomics that another thread may read while it runs.
#include <array>
#include <atomic>
#include <cstdint>
#include <string>

#include "loop/closed_loop.hpp"
#include "loop/daq.hpp"
#include "loop/guard.hpp"
#include "rt/rt_bootstrap.hpp"

namespace nanomrac::loop {

class RunCore {
 public:
  // kMissed: the realtime loop missed more periods than it may (rt/missed_guard.hpp; the
  // services' RT thread decides it, the core never returns it).
  enum class Step { kOk, kDaqTimeout, kDaqError, kDiverged, kGuard, kCancelled, kMissed };

  /// Configure time (allocates; throws std::invalid_argument naming a bad setting).
  /// `timed`: measure the compute time and the theta_c latency (two clock reads per
  /// sample: the services' figures; an offline run has no wall clock to report).
  RunCore(const CoreConfig& core, const control::PlantParameters& theta0, const GuardLimits& guard, double fs,
          bool timed = true);

  /// Sample k: read the ADC, call before_tick() (lockstep: wait for a due theta_c), tick
  /// the core, write the DAC, flag saturation, check the guard. `s` is the sample (also on
  /// kGuard: the sample that tripped it is a sample of the run). Never allocates.
  /// D: Daq or a final backend (TwinDaq: its calls are then not virtual).
  template <class D, class BeforeTick>
  [[nodiscard]] Step tick(D& daq, std::uint64_t k, LoopSample& s, BeforeTick&& before_tick) noexcept {
    const std::int64_t t0 = timed_ ? rt::PeriodicClock::now_ns() : 0;
    double y = 0.0;
    if (daq.read(y) != DaqResult::kOk) return Step::kDaqError;
    before_tick();
    const TickResult r = core_.tick(k, y, s);
    const std::int64_t t1 = timed_ ? rt::PeriodicClock::now_ns() : 0;
    if (r != TickResult::kOk) {
      tick_result_ = r;
      return Step::kDiverged;
    }
    const DaqResult wr = daq.write(s.u);
    if (wr != DaqResult::kOk)
      return wr == DaqResult::kTimeout ? Step::kDaqTimeout : wr == DaqResult::kCancelled ? Step::kCancelled : Step::kDaqError;
    s.u = daq.held();  // the sample is what the DAC holds (Daq::held)
    return after_write(daq.saturated(), s, t0, t1);
  }
  template <class D>
  [[nodiscard]] Step tick(D& daq, std::uint64_t k, LoopSample& s) noexcept {
    return tick(daq, k, s, [] {});
  }

  /// A gated theta_c for the core's lock-free queue (ThetaGate's output).
  bool offer(const ThetaUpdate& t) noexcept { return core_.offer(t); }
  [[nodiscard]] ClosedLoop& core() noexcept { return core_; }
  [[nodiscard]] const ClosedLoop& core() const noexcept { return core_; }
  [[nodiscard]] const GuardLimits& guard_limits() const noexcept { return guard_.limits(); }

  /// Why the run ended at sample k with kDiverged or kGuard, the one text of it (the
  /// run's summary, `mrac sim`): e.g. "guard: position |y| = 61.2 um beyond 50 um at
  /// sample 1234 (loop.guard)". "" for the other steps (their reasons are the driver's).
  [[nodiscard]] std::string describe(Step s, std::uint64_t k) const;

  [[nodiscard]] std::uint64_t saturations() const noexcept { return saturations_.load(std::memory_order_relaxed); }
  /// Compute time of read -> tick (the law), and theta_c latency (the estimator's publish
  /// to its application): log2 histograms in ns, read as percentiles in us.
  [[nodiscard]] double compute_percentile_us(double q) const noexcept { return percentile_us(compute_hist_, q); }
  [[nodiscard]] double compute_max_us() const noexcept {
    return static_cast<double>(compute_max_ns_.load(std::memory_order_relaxed)) * 1e-3;
  }
  [[nodiscard]] double theta_latency_percentile_us(double q) const noexcept { return percentile_us(latency_hist_, q); }

 private:
  using Histogram = std::array<std::atomic<std::uint64_t>, 64>;
  Step after_write(bool saturated, LoopSample& s, std::int64_t t0, std::int64_t t1) noexcept;
  static double percentile_us(const Histogram& h, double q) noexcept;

  ClosedLoop core_;
  TrackingGuard guard_;
  GuardTrip trip_ = GuardTrip::kNone;  // written by the ticking thread before the run's end
  double trip_value_ = 0.0;
  TickResult tick_result_ = TickResult::kOk;
  bool timed_;
  std::atomic<std::uint64_t> saturations_{0};
  Histogram compute_hist_{}, latency_hist_{};
  std::atomic<std::uint64_t> compute_max_ns_{0};
};

}  // namespace nanomrac::loop
