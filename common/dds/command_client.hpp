#pragma once
// The client side of the Command / CommandReply topics: what `mrac ctl`, the launcher,
// the tests and the gateway use to drive the services. A command is identified by
// (sender, request_id) — the sender as DDS authenticates it (dds/identity.hpp), the
// request id random; its issuer is "NAME@<this participant's GUID prefix>" (NAME cut to 39
// characters), which secured services refuse from any other participant, so that a reply
// this client takes (matched by request id, issuer and responder) answers its own command; the responder (mrac-loop, mrac-estimator or mrac-plant, by kind)
// answers on CommandReply; a command re-sent with the same request id is answered again,
// not executed twice. Not for RT threads.

#include <chrono>
#include <cstdint>
#include <optional>
#include <random>
#include <string>

#include "dds/dds.hpp"
#include "idl/nanomracPubSubTypes.h"

namespace nanomrac::dds {

/// The service that answers a command kind.
const char* responder_for(msg::CommandKind k, bool in_process_twin = false) noexcept;

class CommandClient {
 public:
  CommandClient(Participant& p, std::string issuer);

  /// Waits until `n` services read commands and their replies reach us (a writer can
  /// match before its reader: nothing is sent before this).
  bool wait_for_services(int n, std::chrono::milliseconds timeout);

  /// A new command of this kind with a fresh, random request id and our issuer.
  msg::Command make(msg::CommandKind kind);
  /// Sends and waits for the reply of `responder` (nullopt: none within the timeout),
  /// re-sending the same request every kResendEvery until answered.
  static constexpr std::chrono::milliseconds kResendEvery{250};
  std::optional<msg::CommandReply> call(const msg::Command& c, const std::string& responder,
                                        std::chrono::milliseconds timeout);
  /// Sends once, no reply awaited (tests of duplicate delivery use call() twice instead).
  bool send(const msg::Command& c) { return cmd_.write(c); }
  [[nodiscard]] const std::string& issuer() const { return issuer_; }

 private:
  std::string issuer_;
  Writer<msg::Command> cmd_;
  Reader<msg::CommandReply> reply_;
  std::random_device random_;  // /dev/urandom (getrandom) on Linux
};

}  // namespace nanomrac::dds
