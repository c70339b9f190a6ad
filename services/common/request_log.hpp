#pragma once
// Exactly-once commands: the replies a service gave, by (sender, request id), so that a
// command re-sent with the same request id is answered again instead of executed twice.
// The sender is who the command came from as DDS says it (dds::Sender::key: the
// authenticated identity with DDS Security, else the writer's participant), never the
// issuer string a command claims: another participant cannot pre-send someone else's
// request ids and have their commands answered from this cache. An abort is never
// answered from the cache: it is executed every time it arrives (it is idempotent).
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
  /// The reply already given to this command of `sender`, or null.
  [[nodiscard]] const msg::CommandReply* find(const msg::Command& c, const std::string& sender) const {
    auto it = done_.find(Key{sender, c.request_id()});
    return it == done_.end() ? nullptr : &it->second;
  }
  /// The reply of `responder` to `c` from `sender`: nullopt when `mine` is false (another
  /// service answers it); the stored reply for a repeated request (never for an abort);
  /// a refusal for request id 0; else execute(c) (a CommandReply with accepted and reason
  /// set), completed with the request's identity and stamp(reply) (the responder's state,
  /// run and configuration after the command), and remembered.
  template <typename Execute, typename Stamp>
  std::optional<msg::CommandReply> answer(const msg::Command& c, const std::string& sender, bool mine,
                                          const char* responder, Execute&& execute, Stamp&& stamp) {
    if (!mine) return std::nullopt;
    const bool abort = c.kind() == msg::CMD_ABORT;
    if (!abort)
      if (const msg::CommandReply* done = find(c, sender)) return *done;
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
    if (c.request_id() != 0 && !abort) remember(Key{sender, c.request_id()}, r);
    return r;
  }

 private:
  using Key = std::pair<std::string, std::uint64_t>;
  void remember(const Key& k, const msg::CommandReply& r) {
    if (!done_.emplace(k, r).second) return;
    order_.push_back(k);
    if (order_.size() > capacity_) {
      done_.erase(order_.front());
      order_.pop_front();
    }
  }
  std::size_t capacity_;
  std::map<Key, msg::CommandReply> done_;
  std::deque<Key> order_;
};

}  // namespace nanomrac::services
