#include "loop_node.hpp"

#include <algorithm>
#include <thread>

#include <spdlog/spdlog.h>

#include "dds/convert.hpp"

namespace nanomrac::loop {

namespace {
using Clock = config::LoopSettings::Clock;
}  // namespace

LoopNode::LoopNode(const config::ServiceConfig& boot, dds::Participant& part)
    : ManagedNode("mrac-loop", msg::STATE_UNCONFIGURED, "waiting for a configure command",
                  std::chrono::milliseconds(boot.loop.status_period_ms)),
      boot_(boot),
      cfg_(boot),
      part_(part),
      commands_(part, dds::topics::kCommand),
      replies_(part, dds::topics::kCommandReply),
      status_(part, dds::topics::kLoopStatus),
      others_(part, dds::topics::kLoopStatus),
      config_out_(part, dds::topics::kConfig),
      run_out_(part, dds::topics::kRun),
      summary_out_(part, dds::topics::kRunSummary),
      samples_(part, dds::topics::kSamples, &sample_readers_),
      lines_(part, dds::topics::kScanLine),
      events_(part, dds::topics::kScanEvent),
      theta_(part, dds::topics::kThetaC, theta_writers_),
      node_status_(part, dds::topics::kNodeStatus),
      waveforms_(part),
      // The DDS DAQ's endpoints exist from the start and outlive every configuration, so that
      // the plant discovers them with the rest of this participant: endpoints made at the
      // first `configure` had to be discovered before that run's start (5 s), which a secured
      // stage on a loaded host missed (CI: "no mrac-plant answered within 5000 ms"), and
      // LoopStatus.plant_matched can tell a launcher when a `daq: dds` run can start.
      dds_daq_(std::make_unique<DdsDaq>(part, std::chrono::milliseconds(boot.loop.daq_timeout_ms))) {
  publish_status();
}

LoopNode::~LoopNode() {
  if (run_) {
    run_->abort();
    (void)run_->finish();
  }
}

void LoopNode::set_state(msg::NodeState s, std::string reason, msg::FaultCode fault) {
  fault_ = fault;
  ManagedNode::set_state(s, std::move(reason));
}

void LoopNode::watch_others() {
  msg::LoopStatus st;
  eprosima::fastdds::dds::SampleInfo info;
  const std::string me = part_.id();
  while (others_.take(st, info)) {
    const std::string who = dds::participant_of(dds::writer_id(info));
    if (who == me) continue;
    if (!other_ || other_->participant != who)
      spdlog::warn("mrac-loop: another mrac-loop on domain {} (participant {}, {}, run {}): one loop drives a stage",
                   part_.domain(), who, dds::to_string(st.state()), st.run_id());
    other_ = OtherLoop{who, st, std::chrono::steady_clock::now()};
  }
  // A loop that shut down, or has not been heard of for 3 s, is gone.
  if (other_ && (other_->status.state() == msg::STATE_FINALIZED ||
                 std::chrono::steady_clock::now() - other_->seen > std::chrono::seconds(3)))
    other_.reset();
}

std::string LoopNode::look_for_others() {
  // Just up, a loop may not have discovered the others yet: it listens 1.5 s after boot.
  // Then, while a participant named mrac-loop is discovered and not heard from (a loaded
  // host, a secured handshake under way), it waits for that peer's status — for at most
  // kUnheard after the peer's discovery: longer than the lease (deploy/dds/profiles.xml,
  // 4 s), so a loop that died is dropped by then and does not hold a start back.
  using namespace std::chrono;
  constexpr milliseconds kUnheard(6000);
  const auto listen_until = up_since_ + milliseconds(1500);
  const std::string me = part_.id();
  for (;;) {
    watch_others();
    if (other_)
      return "another mrac-loop (participant " + other_->participant + ", " + dds::to_string(other_->status.state()) +
             ", run " + std::to_string(other_->status.run_id()) + ") is on this domain; one loop drives a stage";
    const bool listening = steady_clock::now() < listen_until;
    bool pending = false;
    for (const auto& p : part_.peers()) {
      if (p.name != "mrac-loop" || p.id == me || p.refused) continue;
      if (p.age < kUnheard) {
        pending = true;
      } else if (!p.authenticated) {
        // Discovered, alive beyond its lease, and never authenticated: it may be a loop
        // that this one cannot hear (docs/security.md, a stuck handshake). Not a start.
        return "a participant named mrac-loop (" + p.id + ") has been on this domain for " +
               std::to_string(p.age.count() / 1000) +
               " s and never authenticated with this loop (a stuck DDS Security handshake?): it may be another "
               "loop; one loop drives a stage";
      }
      // Authenticated and alive, and no status of it accepted in kUnheard: not a loop by its
      // identity (a loop's status is believed only from the loop's identity). Not waited for.
    }
    if (!listening && !pending) return {};
    if (status_due()) publish_status();  // a wait of seconds: the status goes on meanwhile
    std::this_thread::sleep_for(milliseconds(20));
  }
}

void LoopNode::publish_status() {
  msg::LoopStatus st;
  st.run_id(run_id_);
  st.state(state_);
  st.fault(fault_);
  st.reason(reason_.substr(0, 255));
  st.config_id(config_id_);
  // A run in progress: its live counters; else the last run's final ones.
  const RunLive l = run_ ? run_->live() : last_.as_live();
  st.k(l.k);
  st.overruns(l.overruns);
  for (int i = 0; i < 8; ++i) st.late_hist()[i] = l.late_hist[i];
  st.compute_p50_us(l.compute_p50_us);
  st.compute_p99_us(l.compute_p99_us);
  st.compute_max_us(l.compute_max_us);
  st.saturations(l.saturations);
  st.theta_sequence(l.theta_sequence);
  st.theta_refusals(l.theta_refusals);
  st.ring_drops(l.ring_drops);
  st.blocks_published(l.blocks_published);
  st.estimator_alive(l.estimator_alive);
  st.rmse_um(l.sliding.rmse_um);
  st.max_err_um(l.sliding.max_err_um);
  st.plant_matched(dds_daq_ && dds_daq_->matched());
  st.estimator_matched(estimator_matched());
  status_.write(st);
  status_sent();
}

void LoopNode::publish_run(bool active) {
  msg::RunInfo r;
  r.run_id(run_id_);
  r.active(active);
  r.config(dds::to_msg(cfg_, config_id_));
  r.spec(run_spec_msg_);
  r.clock(dds::to_msg(run_clock_));
  run_out_.write(r);
}

void LoopNode::configure(const config::ServiceConfig& cfg) {
  cfg_ = cfg;
  set_status_period(std::chrono::milliseconds(cfg_.loop.status_period_ms));
  for (const auto& u : config::unsafe_settings(cfg_)) spdlog::warn("mrac-loop: UNSAFE configuration: {}", u);
  // The process's own settings stay (DDS, real-time options).
  cfg_.dds = boot_.dds;
  cfg_.loop.rt = boot_.loop.rt;
  // The DDS DAQ is the node's (see the constructor); an in-process twin is per configuration.
  if (cfg_.loop.daq == config::LoopSettings::Daq::kDds) {
    dds_daq_->set_timeout(std::chrono::milliseconds(cfg_.loop.daq_timeout_ms));
    daq_ = dds_daq_.get();
  } else {
    twin_daq_ = std::make_unique<TwinDaq>();
    daq_ = twin_daq_.get();
  }
  ++config_id_;
  config_out_.write(dds::to_msg(cfg_, config_id_));
}

bool LoopNode::estimator_ready(std::uint64_t run) {
  msg::NodeStatus st;
  eprosima::fastdds::dds::SampleInfo info;
  while (node_status_.take(st, info))
    if (st.node().to_string() == "mrac-estimator")
      estimators_[dds::participant_of(dds::writer_id(info))] = {st.state(), st.run_id()};
  const auto readers = sample_readers_.participants(), writers = theta_writers_.participants();
  for (const auto& [id, s] : estimators_)
    if (s.first == msg::STATE_ACTIVE && s.second == run && std::find(readers.begin(), readers.end(), id) != readers.end() &&
        std::find(writers.begin(), writers.end(), id) != writers.end())
      return true;
  return false;
}

std::uint64_t LoopNode::start_run(const RunSpec& spec) {
  RunPlan plan;
  plan.cfg = cfg_;
  plan.spec = spec;
  if (spec.table()) plan.tables = waveforms_.tables();
  plan.clock = spec.clock.value_or(cfg_.loop.clock);
  const auto now_us = static_cast<std::uint64_t>(
      std::chrono::duration_cast<std::chrono::microseconds>(std::chrono::system_clock::now().time_since_epoch()).count());
  plan.run_id = std::max(run_id_ + 1, now_us);
  auto engine = std::make_unique<RunEngine>(plan, *daq_, *ring_, &samples_, &theta_,
                                            [this, id = plan.run_id] { return estimator_ready(id); },
                                            &lines_, &events_);  // throws on a bad setting
  run_id_ = plan.run_id;
  run_spec_msg_ = dds::to_msg(spec);
  run_clock_ = plan.clock;
  // Announce the run before its first sample: the estimator and the plant set up for it.
  publish_run(true);
  run_ = std::move(engine);
  rt_logged_ = false;
  run_->start();
  return run_id_;
}

void LoopNode::end_run() {
  last_ = run_->finish();
  run_.reset();
  if (!rt_logged_)
    for (const auto& w : last_.rt_warnings) spdlog::warn("mrac-loop: real time not fully granted: {}", w);
  const RunOutcome& o = last_;
  msg::RunSummary s;
  s.run_id(run_id_);
  s.end(o.end);
  s.reason(o.reason.substr(0, 255));
  s.samples(o.samples);
  s.window(o.window);
  s.rmse_um(o.tracking.rmse_um);
  s.rmse_rel(o.tracking.rmse_rel);
  s.max_err_um(o.tracking.max_err_um);
  s.max_err_rel(o.tracking.max_err_rel);
  s.theta_applied(o.theta_applied);
  s.theta_sequence(o.theta_sequence);
  s.theta_refusals(o.theta_refusals);
  s.estimator_losses(o.estimator_losses);
  s.ring_drops(o.ring_drops);
  s.blocks_published(o.blocks_published);
  s.overruns(o.overruns);
  s.saturations(o.saturations);
  s.compute_p50_us(o.compute_p50_us);
  s.compute_p99_us(o.compute_p99_us);
  s.compute_max_us(o.compute_max_us);
  s.theta_latency_p50_us(o.theta_latency_p50_us);
  s.theta_latency_p99_us(o.theta_latency_p99_us);
  for (int i = 0; i < 8; ++i) s.late_hist()[i] = o.late_hist[i];
  s.axes(static_cast<std::uint32_t>(o.axes));
  s.move(o.move);
  s.settle_ms(o.settle_ms);
  s.settle_reference_model_ms(o.settle_ym_ms);
  s.settle_reference_ms(o.settle_r_ms);
  for (int a = 0; a < twin::kMaxStageAxes; ++a) s.axis_blocks()[a] = o.axis_blocks[a];
  summary_out_.write(s);
  publish_run(false);
  spdlog::info("mrac-loop: run {} {}: {} samples, RMSE ({}) {:.4f} um ({:.2f} %), theta_c {} in force, {} refused, "
               "{} ring drops, {} blocks",
               run_id_, dds::to_string(o.end), o.samples, o.window, o.tracking.rmse_um, 100.0 * o.tracking.rmse_rel,
               o.theta_sequence, o.theta_refusals, o.ring_drops, o.blocks_published);
  if (o.end == msg::RUN_END_FAULT || o.end == msg::RUN_END_ABORTED) {
    spdlog::error("mrac-loop: run {}: {}; DAC driven to {} V", run_id_, o.reason, cfg_.loop.safe_u);
    set_state(msg::STATE_FAULT, "run " + std::to_string(run_id_) + ": " + o.reason, o.fault);
  } else {
    set_state(msg::STATE_INACTIVE, "run " + std::to_string(run_id_) + " " + dds::to_string(o.end) + ": " + o.reason);
  }
}

msg::CommandReply LoopNode::execute(const msg::Command& c) {
  msg::CommandReply r;
  bool ok = true;
  std::string why;
  auto refuse = [&](std::string reason) {
    ok = false;
    why = std::move(reason);
  };
  const std::string in_state = std::string("in state ") + dds::to_string(state_);
  switch (c.kind()) {
    case msg::CMD_CONFIGURE:
      if (state_ == msg::STATE_ACTIVE) refuse("configure refused: run " + std::to_string(run_id_) + " in progress (stop it first)");
      else if (state_ == msg::STATE_FAULT) refuse("configure refused: in fault (" + reason_ + "); clear the fault first");
      else {
        try {
          config::ServiceConfig cfg = dds::from_msg(c.config(), cfg_);
          config::validate(cfg);
          configure(cfg);
          why = "configured (configuration " + std::to_string(config_id_) + ")";
          set_state(msg::STATE_INACTIVE, why);
        } catch (const std::exception& e) {
          refuse(std::string("configuration refused: ") + e.what());
        }
      }
      break;
    case msg::CMD_START_RUN:
      if (state_ == msg::STATE_UNCONFIGURED) refuse("start refused: not configured (send configure first)");
      else if (state_ == msg::STATE_ACTIVE) refuse("start refused: run " + std::to_string(run_id_) + " in progress");
      else if (state_ == msg::STATE_FAULT) refuse("start refused: in fault (" + reason_ + "); clear the fault first");
      else if (const std::string other = look_for_others(); !other.empty())
        refuse("start refused: " + other);
      else {
        try {
          const RunSpec spec = dds::from_msg(c.spec());
          config::validate_run(cfg_, spec);
          start_run(spec);
          why = "run " + std::to_string(run_id_) + " started (" + spec.name + ", " + config::to_string(run_clock_) + ")";
          set_state(msg::STATE_ACTIVE, why);
        } catch (const std::exception& e) {
          refuse(std::string("run spec refused: ") + e.what());
        }
      }
      break;
    case msg::CMD_STOP_RUN:
      if (state_ != msg::STATE_ACTIVE) refuse("stop refused: no run in progress (" + in_state + ")");
      else {
        run_->request_stop();
        end_run();
        why = reason_;
      }
      break;
    case msg::CMD_ABORT:
      if (state_ == msg::STATE_ACTIVE) {
        run_->abort();
        end_run();
        why = reason_;
      } else {
        if (daq_) daq_->safe(cfg_.loop.safe_u);
        why = "no run in progress; DAC at safe_u = " + std::to_string(cfg_.loop.safe_u) + " V";
      }
      break;
    case msg::CMD_CLEAR_FAULT:
      if (state_ != msg::STATE_FAULT) refuse("clear fault refused: not in fault (" + in_state + ")");
      else {
        why = "fault cleared by " + c.issuer().to_string() + " (was: " + reason_ + ")";
        set_state(config_id_ ? msg::STATE_INACTIVE : msg::STATE_UNCONFIGURED, why);
      }
      break;
    case msg::CMD_SET_PAYLOAD:
      if (state_ != msg::STATE_ACTIVE) refuse("set payload refused: no run in progress (" + in_state + ")");
      else {
        (void)daq_->set_payload(c.payload(), c.at_k());
        why = std::string("payload ") + (c.payload() ? "on" : "off") + " at sample " + std::to_string(c.at_k());
      }
      break;
    default: refuse("not a command of mrac-loop");
  }
  r.accepted(ok);
  r.reason(why.substr(0, 255));
  if (!ok) spdlog::warn("mrac-loop: {} from {} refused: {}", dds::to_string(c.kind()), c.issuer().to_string(), why);
  return r;
}

bool LoopNode::mine(msg::CommandKind k) const noexcept {
  switch (k) {
    case msg::CMD_CONFIGURE:
    case msg::CMD_START_RUN:
    case msg::CMD_STOP_RUN:
    case msg::CMD_ABORT:
    case msg::CMD_CLEAR_FAULT: return true;
    case msg::CMD_SET_PAYLOAD: return cfg_.loop.daq == config::LoopSettings::Daq::kTwin;  // else mrac-plant's
    default: return false;  // the estimator's
  }
}

std::optional<msg::CommandReply> LoopNode::handle(const msg::Command& c, const std::string& sender) {
  return answer(c, sender, mine(c.kind()), [this](const msg::Command& x) { return execute(x); });
}

void LoopNode::spin_once(std::chrono::milliseconds max_wait) {
  msg::Command c;
  eprosima::fastdds::dds::SampleInfo info;
  bool first = true;
  while (first ? commands_.take(c, info, std::chrono::duration_cast<std::chrono::microseconds>(max_wait))
               : commands_.take(c, info)) {
    first = false;
    if (auto r = handle(c, dds::sender_of(info).key())) replies_.write(*r);
  }
  if (run_ && !rt_logged_)
    if (const auto* w = run_->rt_warnings()) {
      for (const auto& x : *w) spdlog::warn("mrac-loop: run {}: real time not fully granted: {}", run_id_, x);
      rt_logged_ = true;
    }
  if (run_ && run_->finished()) end_run();
  if (status_due()) {
    watch_others();
    publish_status();
  }
}

void LoopNode::shutdown() {
  if (run_) {
    run_->shutdown();
    end_run();
  }
  set_state(msg::STATE_FINALIZED, "shut down");
  // What a stopping loop said last (the run's summary and its end) reaches the readers
  // before the participant goes with its history: a loaded host's SIGTERM-ed loop exited
  // before its summary was delivered (Services.SigtermEndsAnActiveLoopPromptlyAtASafeValue).
  // Bounded (0.5 s): a reader that died unannounced cannot hold the stop.
  const eprosima::fastrtps::Duration_t bound(0, 500000000);
  for (auto* w : {summary_out_.get(), run_out_.get()}) (void)w->wait_for_acknowledgments(bound);
}

}  // namespace nanomrac::loop
