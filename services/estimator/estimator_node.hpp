#pragma once
// mrac-estimator as a managed node: it follows the loop's configuration (nanomrac/config)
// and runs (nanomrac/run), both transient-local, and re-initialises for every run:
// unconfigured (no configuration seen) -> inactive -> active (a run of the loop: samples
// of that run -> pre-filters -> adaptive law -> theta_c every N samples) -> inactive when
// the run ends. An estimate out of bounds (estimation::out_of_bounds: the adaptation
// diverged) is never published: the estimator re-initialises from the run's initial
// estimate and stays quiet for the warm-up (counted, logged, in its status). Commands:
// freeze / resume adaptation, reset the estimator (to the run's initial estimate),
// answered on CommandReply, exactly once.
//
// theta_c of the run carries its run id and valid_from = k + D, on the absolute mapping
// schedule (k + 1) % N == 0 with sequence number (k + 1) / N, so a restarted estimator
// publishes on the same schedule. The slots of one sample block go out together, with the
// estimate each was mapped from, once the block is processed (up to kThetaSlots per
// message). A refused mapping is replaced by the last good theta_c
// under the new sequence number, so the loop gets one per slot. Joining a run under way
// (first sample k > 0), it warms up for 1 s before publishing. Gap policy: a missing range
// of sample indices is counted and skipped; the filters carry on from the next sample.
// A raster run (docs/scanning.md) has an estimator per axis, each on the samples of its axis
// (SampleBlock.axis) with its axis's design and initial estimate (sim::plan_scan, as the
// offline scan), publishing theta_c for that axis (ControllerParams.axis).

#include <atomic>
#include <chrono>
#include <deque>
#include <memory>
#include <optional>
#include <vector>

#include "config/service_config.hpp"
#include "dds/dds.hpp"
#include "estimation/run_estimator.hpp"
#include "idl/nanomracPubSubTypes.h"
#include "follower_node.hpp"

namespace nanomrac::services {

class EstimatorNode : private FollowerNode {
 public:
  /// stop: makes every wait (back-pressure included) give up at once.
  EstimatorNode(dds::Participant& part, const std::atomic<bool>& stop);
  void spin_once(std::chrono::milliseconds max_wait);
  void shutdown();
  [[nodiscard]] msg::NodeState state() const noexcept { return state_; }
  [[nodiscard]] const std::string& reason() const noexcept { return reason_; }

 private:
  void take_state();
  void begin_run(const msg::RunInfo& info);
  void process(const msg::SampleBlock& b);
  msg::CommandReply execute(const msg::Command& c);
  // Of axis x (a raster's estimators each have their own; NodeStatus reports axis x's).
  [[nodiscard]] std::uint64_t processed() const override { return est_ ? est_->processed() : ended_processed_; }
  [[nodiscard]] std::uint64_t gaps() const override { return est_ ? est_->gaps() : ended_gaps_; }
  /// The estimator of a block's axis (null: an axis this run does not have).
  [[nodiscard]] estimation::RunEstimator* estimator_of(std::uint32_t axis) noexcept {
    return axis == 0 ? est_.get() : axis <= more_.size() ? more_[axis - 1].get() : nullptr;
  }

  const std::atomic<bool>& stop_;
  dds::Reader<msg::SampleBlock> blocks_;
  /// Sends the slots of `pending_` (if any), estimated by `est` of `axis`, and empties it.
  void flush_slots(const estimation::RunEstimator& est, std::uint32_t axis);

  dds::Writer<msg::ControllerParams> theta_;
  msg::ControllerParams pending_;  // the slots of the block being processed
  std::uint64_t ended_run_ = 0;
  std::optional<msg::RunInfo> run_;
  std::optional<msg::RunInfo> waiting_;  // announced, not begun: no samples writer matched yet
  void try_begin(const msg::RunInfo& r);
  std::unique_ptr<estimation::RunEstimator> est_;  // the run's (shared with mrac replay); a raster's axis x
  std::vector<std::unique_ptr<estimation::RunEstimator>> more_;  // a raster's other axes (y)
  std::uint64_t published_ = 0, dropped_blocks_ = 0, ended_processed_ = 0, ended_gaps_ = 0;
  static constexpr std::size_t kEarlyBlocks = 2000;  // 10 s of samples
  std::deque<msg::SampleBlock> early_;               // of a run not announced yet
  estimation::EstimatorConfig ecfg_;
};

}  // namespace nanomrac::services
