#pragma once
// The closed-loop core: everything that happens in one 40 kHz sample between the ADC read
// and the DAC write, for the offline experiments (sim::run) and the loop service alike,
// so that "a distributed lockstep run equals the offline run" follows from sharing this
// code (and a test proves it).
//
// One sample k (Fig. 6 and Section III-B; t = k h, h = 1/fs):
//   1. theta_c updates whose valid_from <= k (policy kAtValidFrom: lockstep, freerun,
//      offline) or that have arrived (kOnArrival: realtime) are swapped into the law, in
//      order, at the sample boundary (one pointer swap between two parameter slots);
//   2. r_k = reference(t), or a scan trajectory's axis at k (+ the harmonic feedforward's
//      correction when enabled);
//      y_m,k = C x_m (the reference model Wm, integrated like the law, r held);
//   3. u_k = MrcLaw::step(r_k, y_k): the law of eq. (6) with its integrator, clamped to
//      the DAC limits, with conditional integration when anti-windup is on;
//   4. x_m advanced over the sample.
// The caller writes u_k to its DAC, adds its DAC's saturation flag, and hands the sample
// on (trace, metrics, SPSC ring).
//
// Threads: offer() is the producer side of a lock-free SPSC queue of theta_c updates (one
// thread: the caller's, or the service's theta_c thread); tick() and theta_pending() are
// the consumer side (the RT thread). Construction maps the run's initial estimate to the
// first theta_c (configure time: allocates, throws std::invalid_argument).
// RT contract: tick(), offer(), theta_pending() never allocate, lock, log or throw (tested).

#include <cstdint>
#include <limits>
#include <memory>
#include <optional>
#include <vector>

#include <Eigen/Core>

#include "control/harmonic_feedforward.hpp"
#include "control/linear_bs3.hpp"
#include "control/mrc_design.hpp"
#include "control/mrc_law.hpp"
#include "control/state_space.hpp"
#include "loop/run_spec.hpp"
#include "rt/spsc_ring.hpp"
#include "scan/trajectory.hpp"

namespace nanomrac::loop {

/// SampleBlock.flags bits (the IDL repeats them).
inline constexpr std::uint32_t kFlagDacSaturated = 1;
inline constexpr std::uint32_t kFlagThetaApplied = 2;

enum class ApplyPolicy { kAtValidFrom, kOnArrival };

struct CoreConfig {
  control::DesignSpec spec = control::DesignSpec::paper();
  RunSpec run;
  /// A scan (scan/trajectory.hpp): r_k is axis `axis` of this trajectory instead of the run's
  /// reference (RunSpec); nullptr: the run's. Not owned: it outlives the core.
  const scan::Trajectory* trajectory = nullptr;
  int axis = 0;
  /// An identification run (RunSpec::identification(), ident/excitation.hpp): its samples x_k
  /// from k = 0 (the last one held after them). Open loop: u_k = x_k (V, the law not run; y_m = y,
  /// so the guard's tracking bound never trips and its position and saturation bounds apply);
  /// closed loop: r_k = x_k (um). nullptr: none.
  std::shared_ptr<const std::vector<double>> excitation;
  bool open_loop = false;
  /// DAC limits on u_dac (V, symmetric); nullopt: none. With anti_windup the integrator
  /// stops at them (conditional integration), else it winds up as in the paper's law.
  std::optional<double> output_limit_v;
  bool anti_windup = false;
  int harmonics = 0;            // adaptive harmonic feedforward (0: off, the paper's scheme)
  double harmonic_rate = 20.0;  // mu (1/s)
  int harmonic_first = 1;
  ApplyPolicy policy = ApplyPolicy::kAtValidFrom;
};

struct ThetaUpdate {
  std::uint64_t seq = 0;         // the estimator's sequence number
  std::uint64_t valid_from = 0;  // sample index from which it applies
  std::int64_t publish_ns = 0;   // the estimator's publication time (0: unknown)
  control::ScaledTheta theta;
};

/// What the loop did at sample k.
struct LoopSample {
  std::uint64_t k = 0;
  double r = 0.0, ym = 0.0, y = 0.0, u = 0.0;  // um, um, um (ADC), V (DAC)
  std::uint32_t flags = 0;
  std::uint64_t theta_seq = 0;                 // theta_c in force at k
  std::int64_t applied_publish_ns = 0;         // of the theta_c applied at k (flag set)
  std::uint32_t axis = 0;                      // the stage's axis (a scan's; 0: a run of one axis)
  double height = 0.0;                         // a scan's height channel at k (on axis 0's sample)
};

enum class TickResult { kOk, kNonFiniteInput, kNonFiniteOutput };
const char* to_string(TickResult r) noexcept;

class ClosedLoop {
 public:
  static constexpr std::size_t kThetaQueue = 1024;

  /// theta0: the initial estimate; throws std::invalid_argument when it maps to no usable
  /// theta_c or a setting is out of range.
  ClosedLoop(const CoreConfig& c, const control::PlantParameters& theta0);

  /// Producer side: queue a checked theta_c. False when the queue is full.
  bool offer(const ThetaUpdate& t) noexcept { return thetas_.push(t); }
  /// Consumer side: a queued update not yet applied.
  [[nodiscard]] bool theta_pending() noexcept { return thetas_.peek() != nullptr; }

  /// One sample (see above). On kNonFinite* the law's output is not to be written.
  [[nodiscard]] TickResult tick(std::uint64_t k, double y, LoopSample& out) noexcept;

  [[nodiscard]] std::uint64_t theta_sequence() const noexcept { return seq_; }
  [[nodiscard]] std::uint64_t theta_applied() const noexcept { return applied_; }
  [[nodiscard]] const control::ThetaC& initial_theta() const noexcept { return theta0_; }
  [[nodiscard]] const CoreConfig& config() const noexcept { return cfg_; }
  [[nodiscard]] double omega_n() const noexcept { return wn_; }
  [[nodiscard]] double h() const noexcept { return h_; }

 private:
  CoreConfig cfg_;
  double h_, wn_;
  control::ThetaC theta0_;
  control::ScaledTheta slots_[2];
  int slot_ = 0;
  control::MrcLaw law_;
  control::StateSpace wm_;
  control::LinearBs3 wm_step_;
  Eigen::VectorXd xm_;
  Eigen::RowVectorXd cm_;
  std::optional<control::HarmonicFeedforward> hff_;
  std::uint64_t seq_ = 0, applied_ = 0;
  std::unique_ptr<rt::SpscRing<ThetaUpdate, kThetaQueue>> theta_ring_;
  rt::SpscRing<ThetaUpdate, kThetaQueue>& thetas_;
};

/// D (theta_delay) and N (map_every) such that the theta_c in flight between their
/// mapping and their valid_from fit the core's queue (D / N + 1 <= kThetaQueue - 1).
/// Throws std::invalid_argument naming both keys.
void validate_theta_schedule(int theta_delay, int map_every);

}  // namespace nanomrac::loop
