#pragma once
// mrac-loop as a managed node (services/common/managed_node.hpp: ROS 2 lifecycle /
// ros2_control), driven by commands over DDS and knowing nothing of processes or signals
// (main.cpp is the shell):
//
//   unconfigured --configure--> inactive --start run--> active --end / stop--> inactive
//        ^   configure (again) ---^   ^                     | fault, abort
//        |                            +----clear fault---- fault
//   shutdown (SIGTERM) from any state: a run is stopped, DAC to safe_u, finalized.
//
// Commands (Command topic, volatile) are answered on CommandReply with accepted/refused,
// the reason (wrong state; the invalid key and its allowed range), the new state and the
// run id. Exactly once: a request id already seen from the same issuer is answered with
// the stored reply, not executed again. The state and its reason are in LoopStatus,
// published every status_period_ms and on every change; the configuration in force on
// nanomrac/config and the run in progress on nanomrac/run (transient-local), each run's
// summary on nanomrac/run/summary when it ends.
//
// Run ids: max(last + 1, wall clock in us): monotonic, unique in a lifetime and across a
// restart (unless the wall clock steps back by more than the downtime).

#include <chrono>
#include <map>
#include <cstdint>
#include <memory>
#include <optional>
#include <string>

#include "config/service_config.hpp"
#include "daq.hpp"
#include "waveform_store.hpp"
#include "dds/dds.hpp"
#include "idl/nanomracPubSubTypes.h"
#include "managed_node.hpp"
#include "run_engine.hpp"

namespace nanomrac::loop {

class LoopNode : public services::ManagedNode {
 public:
  /// boot: the process's settings (DDS, rt options, the DAQ kind until configured).
  LoopNode(const config::ServiceConfig& boot, dds::Participant& part);
  ~LoopNode() override;

  /// Handles the commands that arrived, ends a finished run, publishes status when due.
  /// Waits up to `max_wait` for a command.
  void spin_once(std::chrono::milliseconds max_wait);
  /// Stops a run (DAC to safe_u), publishes the final status.
  void shutdown();

  /// Apply a command as if it came over DDS (tests, and the reply that goes out).
  /// nullopt: the command is not the loop's (another service answers it).
  /// sender: who sent it (dds::Sender::key), what exactly-once is keyed by.
  std::optional<msg::CommandReply> handle(const msg::Command& c, const std::string& sender);

 private:
  [[nodiscard]] bool mine(msg::CommandKind k) const noexcept;
  msg::CommandReply execute(const msg::Command& c);
  void configure(const config::ServiceConfig& cfg);
  std::uint64_t start_run(const RunSpec& spec);
  void end_run();
  void set_state(msg::NodeState s, std::string reason, msg::FaultCode fault = msg::FAULT_NONE);
  void publish_status() override;
  void publish_run(bool active);

  config::ServiceConfig boot_, cfg_;
  dds::Participant& part_;
  dds::Reader<msg::Command> commands_;
  dds::Writer<msg::CommandReply> replies_;
  dds::Writer<msg::LoopStatus> status_;
  // Other loops on this domain (their status): one loop drives a stage, so a start is
  // refused while another one is seen.
  dds::Reader<msg::LoopStatus> others_;
  struct OtherLoop {
    std::string participant;
    msg::LoopStatus status;
    std::chrono::steady_clock::time_point seen;
  };
  std::optional<OtherLoop> other_;
  void watch_others();
  // At a start: why it must not start (another loop is, or may be, on this domain), else "".
  std::string look_for_others();
  std::chrono::steady_clock::time_point up_since_ = std::chrono::steady_clock::now();
  dds::Writer<msg::Configuration> config_out_;
  dds::Writer<msg::RunInfo> run_out_;
  dds::Writer<msg::RunSummary> summary_out_;
  // Who reads the samples and who writes theta_c: a participant on both is an estimator
  // of this loop (LoopStatus.estimator_matched; a lockstep run waits for it).
  dds::MatchedPeers sample_readers_, theta_writers_;
  RunEngine::SampleWriter samples_;
  RunEngine::LineWriter lines_;  // a raster run's completed lines
  RunEngine::EventWriter events_;  // and its line events
  RunEngine::ThetaReader theta_;
  [[nodiscard]] bool estimator_matched() const { return dds::MatchedPeers::common(sample_readers_, theta_writers_); }
  // What a lockstep run starts on (run_engine.cpp): an estimator that reads our samples and
  // writes theta_c (writer-side matches, above) and says, in its NodeStatus, that it is active
  // for `run` — which it says only once its samples reader has our writer (its side of the
  // match: estimator_node.cpp). A participant that died (its matches last until its lease
  // ends) or an estimator whose reader matches later never says so: the first blocks would
  // be lost to it and the run would not be the offline run. Called from the run's thread
  // before its first sample only.
  [[nodiscard]] bool estimator_ready(std::uint64_t run);
  dds::Reader<msg::NodeStatus> node_status_;
  services::WaveformStore waveforms_;  // the uploaded tables a table run names
  std::map<std::string, std::pair<msg::NodeState, std::uint64_t>> estimators_;  // participant -> state, run
  std::unique_ptr<DdsDaq> dds_daq_;    // for the node's life (the constructor says why)
  std::unique_ptr<TwinDaq> twin_daq_;  // the configuration's in-process twin (daq: twin)
  Daq* daq_ = nullptr;                 // the configuration's: one of the two
  std::unique_ptr<RunEngine::Ring> ring_ = std::make_unique<RunEngine::Ring>();
  std::unique_ptr<RunEngine> run_;

  msg::FaultCode fault_ = msg::FAULT_NONE;
  msg::RunSpec run_spec_msg_;
  config::LoopSettings::Clock run_clock_ = config::LoopSettings::Clock::kLockstep;
  RunOutcome last_;
  bool rt_logged_ = false;
};

}  // namespace nanomrac::loop
