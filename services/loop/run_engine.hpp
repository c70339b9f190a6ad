#pragma once
// One run of mrac-loop: the run core (common/loop/run_core.hpp, the one sample step that
// the offline experiments run too) driven by three threads.
//  - RT thread: RunCore::tick (read ADC -> ClosedLoop::tick -> write DAC -> guard), every 1/fs (realtime), as the
//    DAQ paces it (lockstep) or as fast as possible (freerun). It never allocates, locks,
//    logs or calls DDS (except through the DDS DAQ in lockstep mode, paced by mrac-plant
//    by design). It hands every sample to the SPSC ring; a full ring is counted as ring
//    drops (reported, never silent), it never blocks — but in freerun (not real time), where
//    it waits for room instead, so that a freerun run is paced by its slowest reader.
//  - publisher thread: ring -> SampleBlocks (run id, block sequence) -> DDS, with
//    back-pressure: a reader that lags makes the KEEP_ALL writer wait here, never on the
//    RT thread; also the tracking metrics (final window, whole run, live sliding window).
//  - theta_c thread: DDS -> ThetaGate (this run only, from the estimator bound to it,
//    increasing sequence, check, jump policy, valid_from within k + D + N) -> the core's
//    lock-free queue; estimator loss outside lockstep (a lost estimator is unbound, so a
//    restarted one can take over).
//
// theta_c: lockstep: applied exactly at valid_from, waiting for it when it is due (the
// estimator maps on the absolute schedule (k + 1) % N == 0, so the loop knows when one is
// due); if none comes within estimator_timeout_ms the estimator is declared lost and the
// loop runs on the last good theta_c until one arrives again. freerun: at the first tick
// at or after valid_from (never waited for). realtime: at the first tick after arrival.
// Missed periods (realtime): skipped, not caught up; counted as overruns; more than
// loop.rt.max_missed_fraction of the last second's periods is a fault (rt/missed_guard.hpp).
//
// The engine knows nothing of processes, signals or globals: request_stop() and abort()
// end it, so a test can drive it in-process.

#include <array>
#include <atomic>
#include <cstdint>
#include <functional>
#include <memory>
#include <mutex>
#include <string>
#include <thread>
#include <vector>

#include "config/service_config.hpp"
#include "daq.hpp"
#include "dds/dds.hpp"
#include "idl/nanomracPubSubTypes.h"
#include "loop/run_core.hpp"
#include "loop/stage_daq.hpp"
#include "loop/theta_gate.hpp"
#include "loop/tracking.hpp"
#include "scan/analysis.hpp"
#include "scan/image.hpp"
#include "sim/scan.hpp"
#include "rt/missed_guard.hpp"
#include "rt/rt_bootstrap.hpp"
#include "rt/spsc_ring.hpp"

namespace nanomrac::loop {

struct RunPlan {
  std::uint64_t run_id = 0;
  config::ServiceConfig cfg;     // the configuration in force
  RunSpec spec;
  config::LoopSettings::Clock clock = config::LoopSettings::Clock::kLockstep;
  sim::WaveformTables tables;    // a table run's waveforms (the node's WaveformStore)
};

/// Counters of a run in progress, for the periodic status.
struct RunLive {
  std::uint64_t k = 0, overruns = 0, saturations = 0, theta_sequence = 0, theta_refusals = 0, ring_drops = 0;
  std::uint64_t blocks_published = 0;
  bool estimator_alive = true;
  TrackingStats sliding;
  std::array<std::uint64_t, 8> late_hist{};
  double compute_p50_us = 0.0, compute_p99_us = 0.0, compute_max_us = 0.0;
};

/// How a run ended, and what it measured.
struct RunOutcome {
  msg::RunEnd end = msg::RUN_END_COMPLETED;  // the wire's enum (dds::to_string: its text)
  msg::FaultCode fault = msg::FAULT_NONE;
  std::string reason;
  std::uint64_t samples = 0, overruns = 0, saturations = 0, theta_applied = 0, theta_sequence = 0;
  std::uint64_t theta_refusals = 0, ring_drops = 0, estimator_losses = 0, blocks_published = 0, blocks_dropped = 0;
  std::uint64_t theta_foreign = 0;  // of the refusals: from a writer other than the bound estimator
  int axes = 1;                                       // the run's axes
  bool move = false;                                  // a move: its settling (ms; NaN: not within the hold)
  double settle_ms = 0.0, settle_ym_ms = 0.0, settle_r_ms = 0.0;
  std::array<std::uint64_t, twin::kMaxStageAxes> axis_blocks{};  // blocks_published by axis
  TrackingStats tracking;        // the final window (last second) of a completed run, else the whole run
  std::string window;
  double compute_p50_us = 0.0, compute_p99_us = 0.0, compute_max_us = 0.0;
  double theta_latency_p50_us = 0.0, theta_latency_p99_us = 0.0;  // estimator publish -> applied
  std::array<std::uint64_t, 8> late_hist{};
  std::vector<std::string> rt_warnings;  // what real time was not granted
  /// The final counters in the live form (the status between runs); the tracking
  /// figures stand in the sliding window's place.
  [[nodiscard]] RunLive as_live() const;
};

// A raster run (RunSpec::raster(), docs/scanning.md): the two-axis stage's twin in-process
// (loop/stage_daq.hpp, so `loop.daq: twin`), each axis its run core on the scan's trajectory
// (sim::plan_scan: the offline scan's own derivation), all ticked in one RT tick on one sample
// clock; a fault or a guard trip on any axis ends the run for every axis, naming it. Every
// axis's samples go out in SampleBlocks of their axis; theta_c goes to the axis its message
// names, through a gate of that axis's; the publisher thread images the fast and slow axes'
// samples and the height channel (scan/image.hpp) and publishes each completed line
// (ScanLine), and each line's events as the line begins (ScanEvent: its first sample and its
// pixel centres', a trigger output). The run's summary and live tracking figures are the fast axis's.
class RunEngine {
 public:
  using SampleWriter = dds::Writer<msg::SampleBlock>;
  using ThetaReader = dds::Reader<msg::ControllerParams>;
  using LineWriter = dds::Writer<msg::ScanLine>;
  using EventWriter = dds::Writer<msg::ScanEvent>;
  static constexpr std::size_t kRing = std::size_t{1} << 17;  // 3.3 s at 40 kHz, 8 MB
  using Ring = rt::SpscRing<LoopSample, kRing>;

  /// Configure time (allocates, throws std::invalid_argument naming a bad setting).
  /// `ring`: the sample handoff, owned by the node and reused run after run (allocating
  /// and touching 8 MB took up to 25 ms of a start command here); drained at the start.
  /// `samples` and `theta` may be null (no DDS: a test drives tick() itself).
  /// `estimator_matched` (optional): whether an estimator is ready for this run — it reads
  /// `samples` and writes to `theta`, and is active for the run (LoopNode::estimator_ready);
  /// a lockstep run waits for it before its first sample, else for one reader and one writer.
  /// `lines`, `events` (optional): a raster run's completed lines and its line events.
  RunEngine(const RunPlan& plan, Daq& daq, Ring& ring, SampleWriter* samples, ThetaReader* theta,
            std::function<bool()> estimator_matched = {}, LineWriter* lines = nullptr, EventWriter* events = nullptr);
  ~RunEngine();
  RunEngine(const RunEngine&) = delete;
  RunEngine& operator=(const RunEngine&) = delete;

  /// Spawns the three threads.
  void start();
  /// Ends the run at the next sample boundary (graceful: every sample is still published).
  void request_stop() noexcept { stop_.store(true); }
  /// Process shutdown: stop as request_stop(), but give lagging readers at most 200 ms
  /// (a stop request ends the process within a second in every state).
  void shutdown() noexcept {
    hurry_.store(true);
    stop_.store(true);
  }
  /// DAC to safe_u at the next sample; the run ends in fault "aborted".
  void abort() noexcept {
    aborted_.store(true);
    stop_.store(true);
  }
  [[nodiscard]] bool finished() const noexcept { return finished_.load(); }
  /// Joins the threads (waits for the end) and returns the outcome.
  RunOutcome finish();
  [[nodiscard]] RunLive live() const;
  /// What real time was not granted (realtime clock), once the RT thread set itself up;
  /// nullptr before. The RT thread never logs: the node does.
  [[nodiscard]] const std::vector<std::string>* rt_warnings() const noexcept {
    return rt_ready_.load(std::memory_order_acquire) ? &rt_warnings_ : nullptr;
  }
  [[nodiscard]] const RunPlan& plan() const noexcept { return plan_; }

  /// One sample k on the RT thread: read ADC, (lockstep) wait for a due theta_c, tick the
  /// core, write DAC, push the sample. Never allocates, locks or logs (tested).
  using Step = RunCore::Step;
  [[nodiscard]] Step tick(Daq& daq, std::uint64_t k) noexcept;
  /// Non-RT side for tests: the next sample the RT thread produced.
  bool pop_sample(LoopSample& s) noexcept { return ring_.pop(s); }
  /// Non-RT side: a gated theta_c for the core (what the theta_c thread does).
  bool offer_theta(const ThetaUpdate& t) noexcept { return run_.offer(t); }
  [[nodiscard]] std::uint64_t theta_sequence() const noexcept { return run_.core().theta_sequence(); }
  /// The run's axes (1, or a raster's 2).
  [[nodiscard]] int axes() const noexcept { return axes_; }

 private:
  void rt_thread();
  void publisher_thread();
  void theta_thread();
  void wait_for_due_theta(RunCore& core, std::uint64_t k) noexcept;
  /// A raster's tick on a card of several channels (StageDaq in-process, or DdsDaq's channels).
  template <class Card>
  [[nodiscard]] Step tick_stage(Card& card, std::uint64_t k) noexcept;
  [[nodiscard]] RunCore& core(int a) noexcept { return a == 0 ? run_ : *more_[a - 1]; }
  [[nodiscard]] const RunCore& core(int a) const noexcept { return a == 0 ? run_ : *more_[a - 1]; }

  RunPlan plan_;
  Daq& daq_;
  SampleWriter* samples_;
  ThetaReader* theta_;
  std::function<bool()> estimator_matched_;
  // A raster run's scan (null: a run of one axis), in the order they are made.
  std::unique_ptr<sim::ScanConfig> scan_;
  std::unique_ptr<scan::Trajectory> traj_;
  std::unique_ptr<sim::ScanPlan> scan_plan_;
  std::unique_ptr<StageDaq> stage_;  // a raster on the stage's twin in-process (loop.daq: twin)
  DdsDaq* dds_stage_ = nullptr;      // a raster on mrac-plant's channels (loop.daq: dds): daq_
  RunCore run_;                                // axis 0's
  std::vector<std::unique_ptr<RunCore>> more_;  // axes 1 ..
  int axes_ = 1;
  std::atomic<int> fault_axis_{0};
  LineWriter* lines_;
  EventWriter* events_;
  Ring& ring_;
  std::uint64_t n_;               // samples to run (0: until stopped)
  std::uint64_t map_every_, delay_;
  bool lockstep_, freerun_;

  std::thread rt_, pub_, th_;
  std::atomic<bool> stop_{false}, aborted_{false}, hurry_{false}, rt_done_{false}, finished_{false}, rt_ready_{false};
  std::atomic<int> threads_left_{0};
  std::atomic<std::uint64_t> k_{0}, theta_seq_{0}, refusals_{0}, drops_{0}, overruns_{0};
  std::array<std::atomic<std::uint64_t>, twin::kMaxStageAxes> axis_blocks_{};  // blocks_ by axis
  std::atomic<std::uint64_t> blocks_{0}, blocks_dropped_{0}, estimator_losses_{0}, last_theta_ns_{0}, foreign_{0};
  std::atomic<std::uint64_t> lines_dropped_{0};  // a raster's lines no reader took in time
  std::atomic<bool> estimator_alive_{true};
  std::array<std::atomic<std::uint64_t>, 8> late_hist_{};
  std::atomic<double> missed_fraction_{0.0};  // the window's, when the missed guard tripped
  std::atomic<int> step_result_{0};                            // Step of the RT thread's end
  std::atomic<std::uint64_t> fault_k_{0};
  std::vector<std::string> rt_warnings_;                        // written by the RT thread before its loop

  mutable std::mutex metrics_mutex_;  // publisher thread <-> status (never the RT thread)
  /// Under metrics_mutex_: a sample into axis x's tracking figures and a move's settling.
  void account(const LoopSample& s);
  TrackingMetrics metrics_;
  struct MoveSettling {  // a move's, of its axis: the stage's y, y_m and r (scan::Settling)
    int axis;
    scan::Settling y, ym, r;
  };
  std::optional<MoveSettling> settle_;
  TrackingStats sliding_snapshot_;
};

}  // namespace nanomrac::loop
