#pragma once
// Exactly-once commands: the replies a service gave, by (issuer, request id), so that a
// command re-sent with the same request id is answered again instead of executed twice.
// Bounded: the oldest entries are forgotten beyond `capacity`.
#include <cstdint>
#include <deque>
#include <map>
#include <string>
#include <utility>

#include "idl/nanomrac.h"

namespace nanomrac::services {

class RequestLog {
 public:
  explicit RequestLog(std::size_t capacity = 4096) : capacity_(capacity) {}
  /// The reply already given to this command, or null.
  [[nodiscard]] const msg::CommandReply* find(const msg::Command& c) const {
    auto it = done_.find(key(c));
    return it == done_.end() ? nullptr : &it->second;
  }
  void remember(const msg::Command& c, const msg::CommandReply& r) {
    if (!done_.emplace(key(c), r).second) return;
    order_.push_back(key(c));
    if (order_.size() > capacity_) {
      done_.erase(order_.front());
      order_.pop_front();
    }
  }

 private:
  using Key = std::pair<std::string, std::uint64_t>;
  static Key key(const msg::Command& c) { return {c.issuer().to_string(), c.request_id()}; }
  std::size_t capacity_;
  std::map<Key, msg::CommandReply> done_;
  std::deque<Key> order_;
};

}  // namespace nanomrac::services
