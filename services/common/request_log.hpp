#pragma once
// Exactly-once commands: the replies a service gave, by (issuer, request id), so that a
// command re-sent with the same request id is answered again instead of executed twice.
// Bounded: the oldest entries are forgotten beyond `capacity`. answer() is the one way
// every service turns a command into its reply.
#include <cstdint>
#include <deque>
#include <map>
#include <optional>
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
  /// The reply of `responder` to `c`: nullopt when `mine` is false (another service
  /// answers it); the stored reply for a repeated request; a refusal for request id 0;
  /// else execute(c) (a CommandReply with accepted and reason set), completed with the
  /// request's identity and stamp(reply) (the responder's state, run and configuration
  /// after the command), and remembered.
  template <typename Execute, typename Stamp>
  std::optional<msg::CommandReply> answer(const msg::Command& c, bool mine, const char* responder, Execute&& execute,
                                          Stamp&& stamp) {
    if (!mine) return std::nullopt;
    if (const msg::CommandReply* done = find(c)) return *done;
    msg::CommandReply r;
    if (c.request_id() == 0) {
      r.accepted(false);
      r.reason("request_id = 0 is out of range: it must be non-zero (and unique per issuer)");
    } else {
      r = execute(c);
    }
    r.request_id(c.request_id());
    r.issuer(c.issuer());
    r.responder(responder);
    r.kind(c.kind());
    stamp(r);
    if (c.request_id() != 0) remember(c, r);
    return r;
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
