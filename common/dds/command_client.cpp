#include "dds/command_client.hpp"

#include <thread>

namespace nanomrac::dds {

const char* responder_for(msg::CommandKind k, bool in_process_twin) noexcept {
  switch (k) {
    case msg::CMD_SET_PAYLOAD: return in_process_twin ? "mrac-loop" : "mrac-plant";
    case msg::CMD_FREEZE_ADAPTATION:
    case msg::CMD_RESUME_ADAPTATION:
    case msg::CMD_RESET_ESTIMATOR: return "mrac-estimator";
    case msg::CMD_RECORD_START:
    case msg::CMD_RECORD_STOP: return "mrac-recorder";
    default: return "mrac-loop";
  }
}

CommandClient::CommandClient(Participant& p, std::string issuer)
    : issuer_(issuer.substr(0, 64 - 25) + "@" + p.id()),
      cmd_(p, topics::kCommand),
      reply_(p, topics::kCommandReply) {}

bool CommandClient::wait_for_services(int n, std::chrono::milliseconds timeout) {
  const auto end = std::chrono::steady_clock::now() + timeout;
  while (cmd_.matched() < n || reply_.matched() < n) {
    if (std::chrono::steady_clock::now() > end) return false;
    std::this_thread::sleep_for(std::chrono::milliseconds(5));
  }
  return true;
}

msg::Command CommandClient::make(msg::CommandKind kind) {
  msg::Command c;
  // Unpredictable (the kernel's CSPRNG through std::random_device), so that no one who saw
  // earlier requests can guess the next; unique with overwhelming probability.
  std::uint64_t id = 0;
  while (id == 0) id = (static_cast<std::uint64_t>(random_()) << 32) | random_();
  c.request_id(id);
  c.issuer(issuer_);
  c.kind(kind);
  return c;
}

std::optional<msg::CommandReply> CommandClient::call(const msg::Command& c, const std::string& responder,
                                                     std::chrono::milliseconds timeout) {
  auto mine = [&](const msg::CommandReply& r) {
    return r.request_id() == c.request_id() && r.issuer().to_string() == issuer_ &&
           r.responder().to_string() == responder;
  };
  // Calls are sequential: what is in the reader now answers earlier sends (the re-sends of
  // an earlier call, each answered again). Dropped, so that the reply returned is one to
  // a send of this call.
  msg::CommandReply r;
  while (reply_.take(r)) {
  }
  // Re-sent with the same request id until answered: a command written before the
  // responder's reader matched is lost (volatile), and the responder executes a request
  // id once, so re-sending is safe.
  const auto end = std::chrono::steady_clock::now() + timeout;
  for (auto resend = std::chrono::steady_clock::now();;) {
    const auto now = std::chrono::steady_clock::now();
    if (now >= end) return std::nullopt;
    if (now >= resend) {
      if (!cmd_.write(c)) return std::nullopt;
      resend = now + kResendEvery;
    }
    const auto wait = std::min(end, resend) - now;
    if (reply_.take(r, std::chrono::duration_cast<std::chrono::microseconds>(wait)) && mine(r)) return r;
  }
}

}  // namespace nanomrac::dds
