#pragma once
// Who may do what through the gateway: bearer tokens with roles, stored hashed.
//
// Token file (one entry per line, '#' comments):
//   <name> <role> sha256:<64 hex digits>
// name: [A-Za-z0-9_.@-]{1,64}, the identity shown in the lease and the audit (never the
// token); role: viewer (read and stream) < operator (control runs) < admin (configuration,
// breaking a lease). A token is looked up by the SHA-256 of what the client presents
// ("authorization: Bearer <token>"), compared in constant time against every entry (no
// early exit), so the time of a refusal says nothing about how close a guess was.
// deploy/lab.sh makes tokens (openssl rand) and writes only their hashes here.

#include <chrono>
#include <deque>
#include <map>
#include <mutex>
#include <optional>
#include <string>
#include <string_view>
#include <vector>

namespace nanomrac::gateway {

enum class Role { kViewer = 0, kOperator = 1, kAdmin = 2 };
const char* to_string(Role r) noexcept;
/// viewer | operator | admin; throws std::invalid_argument.
Role parse_role(const std::string& s);

struct Identity {
  std::string name;
  Role role = Role::kViewer;
};

/// SHA-256 (OpenSSL) as 64 lower-case hex digits.
std::string sha256_hex(std::string_view data);
/// Constant-time equality of two equally long strings (false for different lengths).
bool constant_time_equal(std::string_view a, std::string_view b) noexcept;

class TokenStore {
 public:
  /// Throws std::invalid_argument naming the file and line of a bad entry, or when the file
  /// is missing, empty, or readable by others than its owner (it is a credential store).
  static TokenStore load(const std::string& path, bool allow_world_readable = false);
  static TokenStore from_text(const std::string& text, const std::string& where);

  /// The identity of a presented token, or nullopt.
  [[nodiscard]] std::optional<Identity> find(std::string_view token) const;
  [[nodiscard]] std::size_t size() const { return entries_.size(); }

 private:
  struct Entry {
    Identity who;
    std::string digest;  // 64 hex
  };
  std::vector<Entry> entries_;
};

/// "Bearer <token>" -> token (empty when the header is not a bearer token).
std::string_view bearer_token(std::string_view authorization) noexcept;

/// The client's host of a gRPC peer string ("ipv4:127.0.0.1:5000" -> "ipv4:127.0.0.1",
/// "ipv6:[::1]:5000" -> "ipv6:[::1]"): what failed authentications are counted by.
std::string peer_host(std::string_view peer);

/// Failed authentications, rate-limited per client host with a lockout: after
/// `max_failures` failures within `window`, every authentication from that host is refused
/// for `lockout` — a valid token too, so that guessing cannot go on, and a lab's own
/// clients on that host wait out the lockout (docs/gateway.md). Bounded memory: hosts
/// whose last failure is older than the window are forgotten, and at most `max_hosts`
/// are tracked (the oldest forgotten first). Thread-safe.
struct AuthPolicy {
  int max_failures = 20;
  std::chrono::seconds window{60};
  std::chrono::seconds lockout{60};
  std::size_t max_hosts = 4096;
  int audited_per_window = 5;  // failures of a host put on the DDS audit topic per window
};
class AuthGuard {
 public:
  using Clock = std::chrono::steady_clock;
  using Policy = AuthPolicy;
  explicit AuthGuard(Policy p = {}) : p_(p) {}
  /// Seconds this host is still locked out for (0: not locked out).
  [[nodiscard]] double locked_for(const std::string& host, Clock::time_point now = Clock::now());
  struct Failure {
    int count = 0;          // failures of this host within the window, this one included
    bool audit = false;     // among the first audited_per_window: worth an entry in the DDS audit
    bool locked = false;    // this failure started a lockout
  };
  Failure fail(const std::string& host, Clock::time_point now = Clock::now());
  [[nodiscard]] const Policy& policy() const noexcept { return p_; }

 private:
  struct Host {
    std::deque<Clock::time_point> failures;
    Clock::time_point locked_until{};
    Clock::time_point last{};
  };
  void prune(Clock::time_point now);
  Policy p_;
  std::mutex mu_;
  std::map<std::string, Host> hosts_;
};

}  // namespace nanomrac::gateway
