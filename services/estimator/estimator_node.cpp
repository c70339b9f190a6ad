#include "estimator_node.hpp"

#include <cmath>
#include <thread>

#include <spdlog/spdlog.h>

#include "dds/convert.hpp"
#include "rt/rt_bootstrap.hpp"
#include "sim/experiment.hpp"
#include "sim/scan.hpp"

namespace nanomrac::services {

EstimatorNode::EstimatorNode(dds::Participant& part, const std::atomic<bool>& stop)
    : FollowerNode(part, "mrac-estimator"),
      stop_(stop),
      blocks_(part, dds::topics::kSamples),
      theta_(part, dds::topics::kThetaC) {
  publish_status();
}

void EstimatorNode::begin_run(const msg::RunInfo& info) {
  const config::ServiceConfig cfg = dds::from_msg(info.config());
  const loop::RunSpec spec = dds::from_msg(info.spec());
  sim::SimConfig s = sim::from_config(cfg, spec);
  if (spec.table()) s.tables = waveforms_.tables();
  ecfg_ = sim::estimator_config(s);
  more_.clear();
  if (spec.staged()) {
    // Each axis's run as the offline scan derives it (sim::plan_scan): its estimator as
    // sim::AxisRun makes it.
    const sim::ScanConfig sc = sim::scan_config(s);
    const scan::Trajectory t(sc.trajectory);
    const sim::ScanPlan plan = sim::plan_scan(sc, t, loop::ApplyPolicy::kAtValidFrom, /*continuous=*/true);
    for (std::size_t a = 0; a < plan.runs.size(); ++a) {
      const sim::SimConfig& r = plan.runs[a];
      auto e = std::make_unique<estimation::RunEstimator>(sim::estimator_config(r), loop::initial_estimate(r.experiment),
                                                          r.experiment.adapt, static_cast<std::uint64_t>(r.estimator.map_every),
                                                          static_cast<std::uint64_t>(r.theta_delay));
      if (a == 0) {
        ecfg_ = sim::estimator_config(r);
        est_ = std::move(e);
      } else {
        more_.push_back(std::move(e));
      }
    }
  } else {
    est_ = std::make_unique<estimation::RunEstimator>(ecfg_, loop::initial_estimate(spec), spec.adapt,
                                                      static_cast<std::uint64_t>(ecfg_.map_every),
                                                      static_cast<std::uint64_t>(s.theta_delay));
  }
  run_ = info;
  run_id_ = info.run_id();
  config_id_ = info.config().config_id();
  published_ = 0;
  set_state(msg::STATE_ACTIVE, "run " + std::to_string(run_id_) + ": " + estimation::to_string(ecfg_.law.kind) +
                                   " law, map every " + std::to_string(est_->map_every()) + ", valid_from = k + " +
                                   std::to_string(est_->theta_delay()) + (spec.adapt ? "" : ", adaptation frozen") +
                                   (more_.empty() ? "" : ", " + std::to_string(1 + more_.size()) + " axes"));
  // Blocks of this run that came before its announcement, in order.
  std::deque<msg::SampleBlock> early;
  early.swap(early_);
  for (const auto& b : early)
    if (b.run_id() == run_id_) process(b);
    else if (b.run_id() > run_id_) early_.push_back(b);
}

void EstimatorNode::try_begin(const msg::RunInfo& r) {
  // Active for a run only once this estimator's samples reader has the loop's writer (its
  // own side of the match): from then on every block of the run reaches it, so "active for
  // run N" in its status is what a lockstep loop may start on (run_engine.cpp). Before it, a
  // block would be lost to a volatile reader and the run joined late (not the offline run).
  if (blocks_.matched() < 1) {
    if (!waiting_ || waiting_->run_id() != r.run_id())
      spdlog::info("mrac-estimator: run {} announced; waiting for its samples (no writer matched yet)", r.run_id());
    waiting_ = r;
    return;
  }
  waiting_.reset();
  try {
    begin_run(r);
  } catch (const std::exception& e) {
    set_state(msg::STATE_FAULT, "run " + std::to_string(r.run_id()) + " refused: " + e.what());
  }
}

void EstimatorNode::take_state() {
  take_configurations();
  if (waiting_) try_begin(*waiting_);
  msg::RunInfo r;
  while (run_in_.take(r)) {
    if (r.active() && r.run_id() != run_id_ && r.run_id() != ended_run_) {
      try_begin(r);
    } else if (!r.active() && waiting_ && waiting_->run_id() == r.run_id()) {
      waiting_.reset();  // it ended before its samples ever came
    } else if (!r.active() && r.run_id() == run_id_ && state_ != msg::STATE_INACTIVE) {
      // The loop declares a run over once its readers acknowledged every block, so what
      // this estimator has not processed yet (it lagged) is in its reader: finish it.
      msg::SampleBlock b;
      if (state_ == msg::STATE_ACTIVE)
        while (blocks_.take(b)) process(b);
      ended_run_ = run_id_;
      const control::PlantParameters p = est_ ? est_->estimator().estimate() : control::PlantParameters{};
      spdlog::info("mrac-estimator: run {} ended; {} theta_c published, {} refused, {} gaps; estimate b0 {:.6g}, a1 "
                   "{:.6g}, a0 {:.6g}",
                   run_id_, published_, est_ ? est_->estimator().refusals() : 0, gaps(), p.b0, p.a1, p.a0);
      ended_processed_ = processed();
      ended_gaps_ = gaps();
      est_.reset();
      more_.clear();
      set_state(msg::STATE_INACTIVE, "run " + std::to_string(run_id_) + " ended");
    }
  }
}

void EstimatorNode::process(const msg::SampleBlock& b) {
  if (b.run_id() != run_id_) {
    // Samples of a run whose announcement has not been taken yet (the two topics are not
    // ordered with each other): keep them until it comes; older runs' are dropped.
    take_state();
    if (b.run_id() != run_id_) {
      if (b.run_id() > run_id_ && early_.size() < kEarlyBlocks) early_.push_back(b);
      else ++dropped_blocks_;
      return;
    }
  }
  if (!est_ || state_ != msg::STATE_ACTIVE) return;
  estimation::RunEstimator* const est = estimator_of(b.axis());
  if (!est) {
    ++dropped_blocks_;  // an axis this run does not have
    return;
  }
  const std::string axis = more_.empty() ? "" : std::string(" axis ") + (b.axis() == 0 ? "x" : b.axis() == 1 ? "y" : "z");
  for (std::uint32_t i = 0; i < b.count(); ++i) {
    const std::uint64_t k = b.first_k() + i;
    const estimation::RunEstimator::Step st = est->sample(k, b.u()[i], b.y()[i]);
    if (st.joined)
      spdlog::info("mrac-estimator: joined run {}{} at sample {}; warming up until sample {}", run_id_, axis, k,
                   est->quiet_until());
    if (st.gap)
      spdlog::warn("mrac-estimator: gap in the samples: expected {}, got {} (gap {} skipped)", st.expected_before, k,
                   est->gaps());
    if (st.restarted) {
      // The adaptation diverged: publish nothing of it. Start again from the run's
      // initial estimate, quiet for the warm-up; the loop runs on its last good theta_c
      // meanwhile (and declares this estimator lost if it stays silent too long).
      spdlog::error("mrac-estimator: run {}{}: {} (restart {}), quiet until sample {}", run_id_, axis,
                    estimation::describe_restart(st, k), est->restarts(), est->quiet_until());
      reason_ = "run " + std::to_string(run_id_) + axis + ": estimate diverged at sample " + std::to_string(k) +
                ", re-initialised " + std::to_string(est->restarts()) + " time(s)";
      publish_status();
      continue;
    }
    if (!st.publish) continue;
    // A slot of the absolute schedule: the theta_c in force after this sample, sent with
    // the block's other slots.
    const estimation::Estimator& e = est->estimator();
    if (pending_.count() == msg::kThetaSlots) flush_slots(*est, b.axis());
    dds::add_slot(pending_, dds::to_slot(est->sequence(k), est->valid_from(k), k, e.theta_c(), st.p,
                                         e.law().normalised_error()));
    ++published_;
  }
  flush_slots(*est, b.axis());
}

void EstimatorNode::flush_slots(const estimation::RunEstimator& est, std::uint32_t axis) {
  if (pending_.count() == 0) return;
  const estimation::Estimator& e = est.estimator();
  pending_.run_id(run_id_);
  pending_.axis(axis);
  pending_.refusals(e.refusals());
  pending_.gaps(est.gaps());
  pending_.adapting(e.adapting());
  pending_.publish_ns(static_cast<std::uint64_t>(rt::PeriodicClock::now_ns()));
  theta_.write_blocking(pending_, [this] { return stop_.load(); });
  pending_ = msg::ControllerParams{};  // unused slots are zeros on the wire and in recordings
}

msg::CommandReply EstimatorNode::execute(const msg::Command& c) {
  msg::CommandReply r;
  r.accepted(true);
  const bool active = state_ == msg::STATE_ACTIVE && est_;
  std::string why;
  switch (c.kind()) {
    case msg::CMD_FREEZE_ADAPTATION:
    case msg::CMD_RESUME_ADAPTATION:
      if (!active) {
        r.accepted(false);
        why = std::string("refused: no run in progress (state ") + dds::to_string(state_) + ")";
      } else {
        est_->set_adapting(c.kind() == msg::CMD_RESUME_ADAPTATION);
        for (auto& m : more_) m->set_adapting(c.kind() == msg::CMD_RESUME_ADAPTATION);
        why = std::string("adaptation ") + (est_->adapting() ? "resumed" : "frozen") + " in run " + std::to_string(run_id_);
      }
      break;
    case msg::CMD_RESET_ESTIMATOR:
      if (!active) {
        r.accepted(false);
        why = std::string("refused: no run in progress (state ") + dds::to_string(state_) + ")";
      } else {
        est_->reset();
        for (auto& m : more_) m->reset();
        why = "estimator reset to the run's initial estimate in run " + std::to_string(run_id_);
      }
      break;
    default:
      r.accepted(false);
      why = "not a command of mrac-estimator";
  }
  r.reason(why);
  spdlog::info("mrac-estimator: {} from {}: {}", dds::to_string(c.kind()), c.issuer().to_string(), why);
  return r;
}

void EstimatorNode::spin_once(std::chrono::milliseconds max_wait) {
  take_state();
  answer_commands(
      [](msg::CommandKind k) {
        return k == msg::CMD_FREEZE_ADAPTATION || k == msg::CMD_RESUME_ADAPTATION || k == msg::CMD_RESET_ESTIMATOR;
      },
      [this](const msg::Command& x) { return execute(x); });
  msg::SampleBlock b;
  if (blocks_.take(b, std::chrono::duration_cast<std::chrono::microseconds>(max_wait))) {
    process(b);
    // Drain what is there, but come back for commands and state now and then.
    for (int i = 0; i < 64 && blocks_.take(b); ++i) process(b);
  }
  if (status_due()) publish_status();
}

void EstimatorNode::shutdown() {
  spdlog::info("mrac-estimator: stopped; run {}: {} theta_c published, {} gaps, {} blocks of unknown runs dropped",
               run_id_, published_, gaps(), dropped_blocks_);
  set_state(msg::STATE_FINALIZED, "shut down");
}

}  // namespace nanomrac::services
