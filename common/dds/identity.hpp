#pragma once
// Who sent a DDS sample, and whether it may have (docs/security.md, "Who may publish what").
//
// With DDS Security every participant's GUID prefix starts with the first 47 bits of
// SHA-256 of its certificate's subject name (the "adjusted participant key", DDS Security
// 1.1 §9.3.3), and the PKI-DH handshake refuses a participant whose GUID does not match
// the certificate it proved it holds. So the publication handle of every sample names the
// authenticated identity of its writer: identity_of() compares it with the subjects of
// nanomrac's identities (deploy/make_dds_pki.sh: "O=nanomrac, CN=<name>"). Readers then
// take a sample only from the identities that may publish its topic (topics.hpp), and
// only when the names the message claims for itself (a reply's responder, a status's
// node) are its writer's — even among authenticated peers, whatever their permissions
// document grants. What they drop is counted and logged (once per writer and topic).
//
// Without security nothing is authenticated: every sample is admitted, the identity is
// "" and a sender is known only by its participant's GUID (which any process on the
// network could claim); the open domain is therefore bound to loopback (docs/security.md).
// Not for RT threads.
#include <array>
#include <cstdint>
#include <map>
#include <string>
#include <string_view>

#include "idl/nanomrac.h"

namespace nanomrac::dds {

/// nanomrac's identities (common/dds/topics.def; deploy/make_dds_pki.sh makes one certificate each).
inline constexpr const char* kIdentities[] = {
#define NANOMRAC_IDENTITY(name, reads_all) #name,
#define NANOMRAC_TOPIC(...)
#include "dds/topics.def"
#undef NANOMRAC_TOPIC
#undef NANOMRAC_IDENTITY
};

using GuidPrefix = std::array<std::uint8_t, 12>;

/// The nanomrac identity whose certificate subject the participant GUID prefix was derived
/// from, or "" when it is none of them (an unsecured participant, or another subject).
[[nodiscard]] std::string identity_of(const GuidPrefix& prefix);
/// The 6 leading bytes a secured participant of `identity` has (bit 47 masked), for tests.
[[nodiscard]] std::array<std::uint8_t, 6> identity_prefix(const std::string& identity);

struct Sender {
  std::string participant;  // the writer's participant GUID prefix, hex
  std::string identity;     // authenticated identity ("" without security)
  /// What requests are keyed by: the authenticated identity, else the participant.
  [[nodiscard]] const std::string& key() const noexcept { return identity.empty() ? participant : identity; }
};
[[nodiscard]] Sender sender_of(const GuidPrefix& prefix);

/// Whether `identity` is among `publishers` (space-separated identity names).
[[nodiscard]] bool listed(std::string_view publishers, std::string_view identity) noexcept;

/// The service name an identity's messages claim ("loop" -> "mrac-loop").
[[nodiscard]] std::string service_of(std::string_view identity);

/// Whether what a message says of its sender is its writer's identity: a reply's responder
/// and a status's node must be the writer's service; other messages claim nothing.
template <typename T>
[[nodiscard]] bool claims_consistent(const T&, std::string_view) noexcept {
  return true;
}
[[nodiscard]] bool claims_consistent(const msg::CommandReply& r, std::string_view identity) noexcept;
[[nodiscard]] bool claims_consistent(const msg::NodeStatus& s, std::string_view identity) noexcept;

/// A command's issuer as CommandClient sends it, "NAME@<participant GUID prefix, 24 hex>":
/// the participant part, or "" when the issuer names none. A secured reader takes a command
/// only when that participant is its writer's (issuer_consistent), so that no one can send
/// commands under another client's issuer and have that client take the replies for its own.
[[nodiscard]] std::string_view issuer_participant(std::string_view issuer) noexcept;
template <typename T>
[[nodiscard]] bool issuer_consistent(const T&, const Sender&) noexcept {
  return true;
}
[[nodiscard]] bool issuer_consistent(const msg::Command& c, const Sender& s) noexcept;

/// Counts and logs (first per writer and topic, then every 1000th) a sample a reader refused.
void note_refused(const std::string& topic, const Sender& s, const char* why);
/// The samples refused so far in this process, by topic.
[[nodiscard]] std::map<std::string, std::uint64_t> refused_counts();
[[nodiscard]] std::uint64_t refused_total();

}  // namespace nanomrac::dds
