#pragma once
// What mrac-estimator and mrac-plant share as managed nodes (managed_node.hpp) that follow
// the loop: the configuration and run they follow (nanomrac/config, nanomrac/run:
// transient-local), NodeStatus (every 200 ms and on every change), and the command path
// (Command -> ManagedNode::answer -> CommandReply, exactly once).
#include <chrono>
#include <cstdint>
#include <string>

#include <spdlog/spdlog.h>

#include "dds/convert.hpp"
#include "dds/dds.hpp"
#include "idl/nanomracPubSubTypes.h"
#include "managed_node.hpp"
#include "waveform_store.hpp"

namespace nanomrac::services {

class FollowerNode : public ManagedNode {
 protected:
  FollowerNode(dds::Participant& part, const char* name)
      : ManagedNode(name, msg::STATE_UNCONFIGURED, "waiting for the loop's configuration", std::chrono::milliseconds(200)),
        config_in_(part, dds::topics::kConfig),
        run_in_(part, dds::topics::kRun),
        commands_(part, dds::topics::kCommand),
        replies_(part, dds::topics::kCommandReply),
        status_(part, dds::topics::kNodeStatus),
        waveforms_(part) {}
  ~FollowerNode() override = default;

  /// The counters this node reports: samples or DAC commands this run, and gaps.
  [[nodiscard]] virtual std::uint64_t processed() const = 0;
  [[nodiscard]] virtual std::uint64_t gaps() const { return 0; }

  void publish_status() override {
    msg::NodeStatus st;
    st.node(name_);
    st.state(state_);
    st.reason(reason_.substr(0, 255));
    st.run_id(run_id_);
    st.config_id(config_id_);
    st.processed(processed());
    st.gaps(gaps());
    status_.write(st);
    status_sent();
  }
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
    while (commands_.take(c, info))
      if (const auto r = answer(c, dds::sender_of(info).key(), mine(c.kind()), execute)) replies_.write(*r);
  }

  dds::Reader<msg::Configuration> config_in_;
  dds::Reader<msg::RunInfo> run_in_;
  dds::Reader<msg::Command> commands_;
  dds::Writer<msg::CommandReply> replies_;
  dds::Writer<msg::NodeStatus> status_;
  WaveformStore waveforms_;  // the uploaded tables a table run names
};

}  // namespace nanomrac::services
