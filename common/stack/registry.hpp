#pragma once
// The machine's registry of DDS domain ids: a stack (the tests' stages and stacks, the
// network-namespace tests, deploy/lab.sh) leases its domain here, so that no two stacks
// running at once share one, whoever started them.
//
// Protocol: one lock file per domain id in lock_dir() (`domain-<id>.lock`), held with
// flock(LOCK_EX | LOCK_NB) for as long as the lease lives. The kernel releases a flock when
// its descriptor closes, so a holder that dies (SIGKILL included) frees its domain: no stale
// entry outlives its process, and nothing has to be cleaned. A domain is tried in turn from
// an offset derived from the pid (holders started together do not all contend for the
// first), over the whole pool.
//
// One implementation: C++ holders (tests/support/stage.hpp) use DomainLease; programs in
// other languages hold a lease through `mrac stack domain` (clients/mrac/stack_command.hpp),
// which prints the id and holds it until its standard input closes.
#include <string>

namespace nanomrac::stack {

/// The pool leases come from: [kFirstDomain, kLastDomain] (Fast DDS's domain ids go to 232;
/// 0 is the lab's default and never leased; the ports of a domain are 7400 + 250 d + ...).
inline constexpr int kFirstDomain = 1;
inline constexpr int kLastDomain = 232;

/// $NANOMRAC_LOCK_DIR, else /tmp/nanomrac-locks (made, mode 1777, when missing: every user
/// of the machine shares it).
std::string lock_dir();

class DomainLease {
 public:
  /// Leases a free domain id of [first, last]. Throws std::invalid_argument for a range
  /// outside the pool and std::runtime_error naming the range and the directory when every
  /// id of it is held (or the directory cannot be used).
  static DomainLease acquire(int first = kFirstDomain, int last = kLastDomain);
  DomainLease(DomainLease&& o) noexcept;
  DomainLease& operator=(DomainLease&& o) noexcept;
  DomainLease(const DomainLease&) = delete;
  DomainLease& operator=(const DomainLease&) = delete;
  ~DomainLease();

  [[nodiscard]] int domain() const noexcept { return domain_; }
  /// Whether another holder (this process or any other) holds `domain` now.
  static bool held(int domain);

 private:
  DomainLease(int domain, int fd) noexcept : domain_(domain), fd_(fd) {}
  int domain_ = -1;
  int fd_ = -1;
};

}  // namespace nanomrac::stack
