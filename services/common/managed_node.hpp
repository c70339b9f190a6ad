#pragma once
// The one managed-node base of the services (ROS 2's lifecycle node, as ros2_control uses
// it): mrac-loop, mrac-estimator, mrac-plant and mrac-recorder are each a ManagedNode.
//
//   unconfigured --configure--> inactive <--run / file--> active
//        any state --error--> fault --clear / next run--> inactive | unconfigured | active
//        any state --shutdown--> finalized (terminal)
//
// What it gives each node, once:
// - the lifecycle state and its reason; set_state() is the one way to change them: it logs
//   "NAME: STATE (reason)" and publishes the node's status at once (status on every change);
//   a transition out of `finalized` is refused (logged, not made): a node that shut down
//   says so to the end;
// - the status cadence: status_due() every `status_period`, publish_status() (the node's
//   own status message: LoopStatus, NodeStatus, RecorderStatus) restarts it;
// - commands answered exactly once (request_log.hpp: by the authenticated issuer and the
//   request id; an abort always executed), each reply stamped with the node's state, run
//   and configuration.
// The process around a node (flags, configuration, signals with a stop deadline, the health
// file, the crash supervisor) is service_main.hpp's.
#include <chrono>
#include <cstdint>
#include <optional>
#include <string>
#include <utility>

#include <spdlog/spdlog.h>

#include "dds/convert.hpp"
#include "idl/nanomracPubSubTypes.h"
#include "request_log.hpp"

namespace nanomrac::services {

class ManagedNode {
 public:
  ManagedNode(const ManagedNode&) = delete;
  ManagedNode& operator=(const ManagedNode&) = delete;

  [[nodiscard]] msg::NodeState state() const noexcept { return state_; }
  [[nodiscard]] const std::string& reason() const noexcept { return reason_; }
  [[nodiscard]] std::uint64_t run_id() const noexcept { return run_id_; }

  /// Whether the lifecycle allows from -> to (every transition but out of finalized).
  static constexpr bool allowed(msg::NodeState from, msg::NodeState /*to*/) noexcept {
    return from != msg::STATE_FINALIZED;
  }

 protected:
  ManagedNode(const char* name, msg::NodeState initial, std::string reason, std::chrono::milliseconds status_period)
      : name_(name), state_(initial), reason_(std::move(reason)), status_period_(status_period) {}
  virtual ~ManagedNode() = default;

  /// The node's status message, written now; implementations end with status_sent().
  virtual void publish_status() = 0;

  /// The one way to change the state (and its reason): logged, and the status published.
  void set_state(msg::NodeState s, std::string reason) {
    if (!allowed(state_, s)) {
      spdlog::error("{}: {} -> {} ({}) is not a transition of the lifecycle: stays {}", name_, dds::to_string(state_),
                    dds::to_string(s), reason, dds::to_string(state_));
      return;
    }
    state_ = s;
    reason_ = std::move(reason);
    spdlog::info("{}: {} ({})", name_, dds::to_string(s), reason_);
    publish_status();
  }
  void status_sent() { next_status_ = std::chrono::steady_clock::now() + status_period_; }
  [[nodiscard]] bool status_due() const { return std::chrono::steady_clock::now() >= next_status_; }
  void set_status_period(std::chrono::milliseconds p) { status_period_ = p; }

  /// The reply to a command, executed at most once per (issuer, request id): nullopt when
  /// it is not this node's (`mine` false) and nothing is to be said. execute(command)
  /// returns the reply (accepted, reason).
  template <typename Execute>
  std::optional<msg::CommandReply> answer(const msg::Command& c, const std::string& sender, bool mine,
                                          Execute&& execute) {
    return requests_.answer(c, sender, mine, name_, std::forward<Execute>(execute), [this](msg::CommandReply& r) {
      r.state(state_);
      r.run_id(run_id_);
      r.config_id(config_id_);
    });
  }

  const char* name_;
  msg::NodeState state_;
  std::string reason_;
  std::uint64_t run_id_ = 0, config_id_ = 0;

 private:
  RequestLog requests_;
  std::chrono::milliseconds status_period_;
  std::chrono::steady_clock::time_point next_status_{};
};

}  // namespace nanomrac::services
