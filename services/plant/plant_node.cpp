#include "plant_node.hpp"

#include <thread>

#include <spdlog/spdlog.h>

#include "config/service_config.hpp"
#include "dds/convert.hpp"
#include "scan/trajectory.hpp"
#include "sim/experiment.hpp"
#include "sim/scan.hpp"

namespace nanomrac::services {

PlantNode::PlantNode(dds::Participant& part)
    : FollowerNode(part, "mrac-plant"),
      daq_in_(part, dds::topics::kDaqCommand, this),
      daq_out_(part, dds::topics::kDaqSample),
      truth_(part, dds::topics::kPlantTruth) {
  publish_status();
}

PlantNode::~PlantNode() { daq_in_.get()->set_listener(nullptr); }

void PlantNode::take_state() {
  std::lock_guard<std::mutex> lock(mutex_);
  take_configurations();
  msg::RunInfo r;
  while (run_in_.take(r)) {
    announced_ = r;
    if (pending_start_ && pending_start_->run_id() == r.run_id()) {
      const msg::DaqCommand c = *pending_start_;
      pending_start_.reset();
      start(c);  // owner_ was set when the start came
    }
    if (!r.active() && r.run_id() == run_id_ && twin_ && (state_ == msg::STATE_ACTIVE || orphaned_)) {
      orphaned_ = false;
      spdlog::info("mrac-plant: run {} ended after {} samples ({} repeated commands answered again, {} foreign "
                   "commands ignored)",
                   run_id_, served_, repeats_, foreign_);
      twin_.reset();
      set_state(msg::STATE_INACTIVE, "run " + std::to_string(run_id_) + " ended");
    }
  }
}

void PlantNode::start(const msg::DaqCommand& cmd) {
  // The loop announces a run before its first DAQ command, but the two topics are not
  // ordered with each other: a start before its announcement waits for it.
  if (!(announced_ && announced_->run_id() == cmd.run_id())) {
    pending_start_ = cmd;
    return;
  }
  const config::ServiceConfig cfg = dds::from_msg(announced_->config());
  const loop::RunSpec spec = dds::from_msg(announced_->spec());
  sim::SimConfig sc = sim::from_config(cfg, spec);
  if (spec.table()) sc.tables = waveforms_.tables();
  const twin::TwinParams tp = sim::twin_params(sc);
  twin::StageParams stage;
  try {
    if (spec.staged()) {
      // The stage mrac-loop scans (sim::plan_scan of the run's scan: each axis's twin, the
      // coupling, the sample).
      const sim::ScanConfig scan = sim::scan_config(sc);
      const scan::Trajectory traj(scan.trajectory);
      stage = sim::plan_scan(scan, traj, loop::ApplyPolicy::kAtValidFrom, /*continuous=*/true).stage;
    } else {
      stage.axes = 1;
      stage.axis[0] = tp;
      stage.surface.reset();
    }
    twin_ = std::make_unique<twin::StageTwin>(stage);
  } catch (const std::invalid_argument& e) {
    // The loop accepted the run, so this plant lacks what it has (a table it never got): no
    // answer, and the loop's DAQ timeout ends the run; the reason is here and in our status.
    spdlog::error("mrac-plant: run {} not served: {}", cmd.run_id(), e.what());
    twin_.reset();
    set_state(msg::STATE_INACTIVE, "run " + std::to_string(cmd.run_id()) + " not served: " + e.what());
    return;
  }
  orphaned_ = false;
  run_id_ = cmd.run_id();
  config_id_ = announced_->config().config_id();
  served_ = repeats_ = foreign_ = 0;
  foreign_logged_.clear();
  payload_at_ = UINT64_MAX;
  if (pending_payload_ && pending_payload_->run_id == run_id_) {
    payload_at_ = pending_payload_->at_k;
    payload_on_ = pending_payload_->on;
  }
  pending_payload_.reset();
  msg::DaqSample out;
  out.run_id(run_id_);
  out.k(0);
  sample_into(out);
  daq_out_.write(out);
  last_out_ = out;
  set_state(msg::STATE_ACTIVE, "run " + std::to_string(run_id_) + ": " +
                                   (tp.mode == twin::TwinParams::Mode::kIdeal ? "ideal" : "full") + " twin" +
                                   (stage.axes > 1 ? " of " + std::to_string(stage.axes) + " axes" : ""));
}

void PlantNode::sample_into(msg::DaqSample& out) {
  std::array<double, twin::kMaxStageAxes> y{};
  twin_->read_adc(y.data());
  out.y(y[0]);
  for (int a = 1; a < twin::kMaxStageAxes; ++a) out.y_more()[a - 1] = y[a];
  out.height(twin_->read_height());
}

msg::CommandReply PlantNode::execute(const msg::Command& c) {
  msg::CommandReply r;
  std::lock_guard<std::mutex> lock(mutex_);
  if (announced_ && announced_->active() && announced_->run_id() != run_id_) {
    // The run is announced but its first DAQ command has not come yet: apply at its start.
    pending_payload_ = {announced_->run_id(), c.payload(), c.at_k()};
    r.accepted(true);
    r.reason(std::string("payload ") + (c.payload() ? "on" : "off") + " at sample " + std::to_string(c.at_k()) +
             " of run " + std::to_string(announced_->run_id()));
  } else if (state_ != msg::STATE_ACTIVE || !twin_) {
    r.accepted(false);
    r.reason(std::string("set payload refused: no run in progress (state ") + dds::to_string(state_) + ")");
  } else {
    payload_on_ = c.payload();
    payload_at_ = std::max(c.at_k(), x().sample());
    r.accepted(true);
    r.reason(std::string("payload ") + (payload_on_ ? "on" : "off") + " at sample " + std::to_string(payload_at_));
  }
  spdlog::info("mrac-plant: set payload from {}: {}", c.issuer().to_string(), r.reason().to_string());
  return r;
}

void PlantNode::on_data_available(eprosima::fastdds::dds::DataReader*) {
  msg::DaqCommand cmd;
  eprosima::fastdds::dds::SampleInfo info;
  std::lock_guard<std::mutex> lock(mutex_);
  while (daq_in_.take(cmd, info)) serve(cmd, dds::writer_id(info));
}

void PlantNode::serve(const msg::DaqCommand& cmd, const std::string& writer) {
  // One loop owns the plant while its run is active: commands of any other writer are
  // ignored (counted, logged once per writer).
  // A start of the run the loop announced last, newer than ours, from another writer: the
  // loop that owned our run is gone (killed and restarted: its run never ended) and the
  // loop's announcement (nanomrac/run, only the loop's identity may publish it) says who
  // owns the plant now.
  // A run whose loop went out of reach: its loop back (its own command of the run: resume at
  // the sample it asks for), or another run's start (the run is left).
  if (twin_ && orphaned_) {
    if (writer == owner_ && cmd.run_id() == run_id_ && !cmd.start()) {
      orphaned_ = false;
      spdlog::info("mrac-plant: run {}: its loop {} is back: resuming at sample {}", run_id_, owner_, x().sample());
      set_state(msg::STATE_ACTIVE, "run " + std::to_string(run_id_) + " resumed: its loop is back");
    } else if (cmd.start() && cmd.run_id() != run_id_) {
      spdlog::warn("mrac-plant: run {} left unfinished after {} samples: run {} started (its loop {} was gone)", run_id_,
                   served_, cmd.run_id(), owner_);
      twin_.reset();
      orphaned_ = false;
      set_state(msg::STATE_INACTIVE, "run " + std::to_string(run_id_) + " left: run " + std::to_string(cmd.run_id()) +
                                         " started");
    }
  }
  if (twin_ && state_ == msg::STATE_ACTIVE && writer != owner_ && cmd.start() && cmd.run_id() > run_id_ &&
      announced_ && announced_->active() && announced_->run_id() == cmd.run_id()) {
    spdlog::warn("mrac-plant: run {} left unfinished after {} samples: the loop announced run {} (its loop {} is gone)",
                 run_id_, served_, cmd.run_id(), owner_);
    twin_.reset();
    set_state(msg::STATE_INACTIVE, "run " + std::to_string(run_id_) + " left: the loop started run " +
                                       std::to_string(cmd.run_id()));
  }
  if (twin_ && (state_ == msg::STATE_ACTIVE || orphaned_) && writer != owner_) {
    ++foreign_;
    if (foreign_logged_.insert(writer).second)
      spdlog::warn("mrac-plant: DAQ command from {} ignored: the plant serves run {} of {}", writer, run_id_, owner_);
    return;
  }
  if (cmd.start()) {
    if (twin_ && cmd.run_id() == run_id_) {
      if (x().sample() == 0) daq_out_.write(last_out_);  // a repeated start: answer again
      return;
    }
    owner_ = writer;
    start(cmd);
    return;
  }
  if (!twin_ || cmd.run_id() != run_id_) {
    spdlog::warn("mrac-plant: DAC command of run {} for sample {}, no such run here: ignored", cmd.run_id(), cmd.k());
    return;
  }
  if (cmd.k() + 1 == x().sample()) {
    daq_out_.write(last_out_);  // repeated (its answer was lost): the same answer again
    ++repeats_;
    return;
  }
  if (cmd.k() != x().sample()) {
    spdlog::warn("mrac-plant: DAC command for sample {}, expected {}: ignored", cmd.k(), x().sample());
    return;
  }
  if (x().sample() == payload_at_) x().set_payload(payload_on_);
  const std::array<double, twin::kMaxStageAxes> u{cmd.u(), cmd.u_more()[0], cmd.u_more()[1]};
  twin_->write_dac(u.data());  // every axis one sample on (the axes beyond the run's: not read)
  msg::DaqSample out;
  out.run_id(run_id_);
  out.k(x().sample());
  sample_into(out);
  daq_out_.write(out);
  last_out_ = out;
  if (++served_ % 400 == 0) {
    msg::PlantTruth t;
    t.run_id(run_id_);
    t.k(x().sample());
    t.position(x().true_position());
    t.amplifier_v(x().amplifier_voltage());
    t.payload(x().payload());
    t.b0(x().stage().b0);
    t.a1(x().stage().a1);
    t.a0(x().stage().a0);
    truth_.write(t);
  }
}

void PlantNode::spin_once(std::chrono::milliseconds max_wait) {
  take_state();
  {
    // The loop that owns the run is out of reach (its participant's lease ended: killed, or
    // a link cut longer than the lease): the plant is free for the next loop's run, and keeps
    // this one's twin, so that the run resumes where it was if its loop comes back — a loop
    // waiting for a sample resends its command every 20 ms (services/loop/daq.cpp); without
    // this, a cut past the lease left the loop waiting for ever for a plant that had dropped
    // its run. (matched() is asked before taking mutex_: Fast DDS holds the reader's lock
    // while it calls on_data_available, which takes mutex_.)
    const bool no_loop = daq_in_.matched() == 0;
    std::lock_guard<std::mutex> lock(mutex_);
    if (no_loop && state_ == msg::STATE_ACTIVE && twin_) {
      spdlog::warn("mrac-plant: run {}: its loop {} is gone after {} samples: the run is kept, to resume at sample {} if "
                   "its loop comes back",
                   run_id_, owner_, served_, x().sample());
      orphaned_ = true;
      set_state(msg::STATE_INACTIVE, "run " + std::to_string(run_id_) + ": its loop is gone (kept, to resume if it comes back)");
    }
  }
  answer_commands([](msg::CommandKind k) { return k == msg::CMD_SET_PAYLOAD; },
                  [this](const msg::Command& x) { return execute(x); });
  // The DAC commands are served by on_data_available; state and commands are looked at
  // every max_wait.
  std::this_thread::sleep_for(max_wait);
  if (status_due()) {
    std::lock_guard<std::mutex> lock(mutex_);
    publish_status();
  }
}

void PlantNode::shutdown() {
  std::lock_guard<std::mutex> lock(mutex_);
  set_state(msg::STATE_FINALIZED, "shut down");
}

}  // namespace nanomrac::services
