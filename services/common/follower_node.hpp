#pragma once
// What mrac-estimator and mrac-plant share as nodes that follow the loop: their
// lifecycle state and its reason, the configuration and run they follow (nanomrac/config,
// nanomrac/run: transient-local), NodeStatus (every 200 ms and on every change), and the
// command path (Command -> RequestLog::answer -> CommandReply, exactly once).
#include <chrono>
#include <cstdint>
#include <string>

#include <spdlog/spdlog.h>

#include "dds/convert.hpp"
#include "dds/dds.hpp"
#include "idl/nanomracPubSubTypes.h"
#include "request_log.hpp"

namespace nanomrac::services {

class FollowerNode {
 protected:
  FollowerNode(dds::Participant& part, const char* name)
      : name_(name),
        config_in_(part, dds::topics::kConfig),
        run_in_(part, dds::topics::kRun),
        commands_(part, dds::topics::kCommand),
        replies_(part, dds::topics::kCommandReply),
        status_(part, dds::topics::kNodeStatus) {}
  virtual ~FollowerNode() = default;

  /// The counters this node reports: samples or DAC commands this run, and gaps.
  [[nodiscard]] virtual std::uint64_t processed() const = 0;
  [[nodiscard]] virtual std::uint64_t gaps() const { return 0; }

  void set_state(msg::NodeState s, std::string reason) {
    state_ = s;
    reason_ = std::move(reason);
    spdlog::info("{}: {} ({})", name_, dds::to_string(s), reason_);
    publish_status();
  }
  void publish_status() {
    msg::NodeStatus st;
    st.node(name_);
    st.state(state_);
    st.reason(reason_.substr(0, 255));
    st.run_id(run_id_);
    st.config_id(config_id_);
    st.processed(processed());
    st.gaps(gaps());
    status_.write(st);
    next_status_ = std::chrono::steady_clock::now() + std::chrono::milliseconds(200);
  }
  [[nodiscard]] bool status_due() const { return std::chrono::steady_clock::now() >= next_status_; }
  /// The loop's configurations seen: unconfigured -> inactive at the first.
  void take_configurations() {
    msg::Configuration c;
    while (config_in_.take(c)) {
      config_id_ = c.config_id();
      if (state_ == msg::STATE_UNCONFIGURED)
        set_state(msg::STATE_INACTIVE, "configuration " + std::to_string(config_id_) + " seen");
    }
  }
  /// Answers the commands that arrived: mine(kind) says which are this node's,
  /// execute(command) returns the reply (accepted, reason).
  template <typename Mine, typename Execute>
  void answer_commands(Mine&& mine, Execute&& execute) {
    msg::Command c;
    eprosima::fastdds::dds::SampleInfo info;
    while (commands_.take(c, info)) {
      const auto r = requests_.answer(c, dds::sender_of(info).key(), mine(c.kind()), name_, execute,
                                      [this](msg::CommandReply& x) {
        x.state(state_);
        x.run_id(run_id_);
        x.config_id(config_id_);
      });
      if (r) replies_.write(*r);
    }
  }

  const char* name_;
  dds::Reader<msg::Configuration> config_in_;
  dds::Reader<msg::RunInfo> run_in_;
  dds::Reader<msg::Command> commands_;
  dds::Writer<msg::CommandReply> replies_;
  dds::Writer<msg::NodeStatus> status_;
  RequestLog requests_;
  msg::NodeState state_ = msg::STATE_UNCONFIGURED;
  std::string reason_ = "waiting for the loop's configuration";
  std::uint64_t config_id_ = 0, run_id_ = 0;
  std::chrono::steady_clock::time_point next_status_{};
};

}  // namespace nanomrac::services
