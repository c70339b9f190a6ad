#pragma once
// The operator lease: one client controls the stage at a time. A lease belongs to an
// identity (a token's name), has a TTL and renews itself only when the holder renews it;
// an expired lease frees itself (checked on every call, no timer thread). Mutating calls
// need the caller to hold it (FAILED_PRECONDITION naming the holder otherwise); an admin
// can break it. The clock is a parameter so that tests step time. Thread-safe.

#include <chrono>
#include <mutex>
#include <optional>
#include <string>

namespace nanomrac::gateway {

class LeaseManager {
 public:
  using Clock = std::chrono::steady_clock;
  static constexpr double kMinTtlS = 1.0, kMaxTtlS = 3600.0, kDefaultTtlS = 30.0;

  struct View {
    bool held = false;
    std::string holder;
    std::string lease_id;       // filled only for the holder
    double expires_in_s = 0.0;
    std::uint64_t acquired_unix_ms = 0;
  };
  /// Ok (a view of the lease) or the reason of a refusal (the caller maps it to a status).
  struct Result {
    bool ok = false;
    std::string error;
    View lease;
  };

  /// ttl 0: the default; outside [1, 3600] s: refused naming the range.
  Result acquire(const std::string& who, double ttl_s, Clock::time_point now = Clock::now());
  Result renew(const std::string& who, const std::string& lease_id, double ttl_s, Clock::time_point now = Clock::now());
  Result release(const std::string& who, const std::string& lease_id, Clock::time_point now = Clock::now());
  /// Admin: frees the lease whoever holds it; the view is the broken lease.
  Result break_lease(Clock::time_point now = Clock::now());
  /// Empty when `who` holds the lease; else why not ("held by 'alice' for 12.5 s more" or
  /// "no client holds the operator lease: acquire it first").
  std::string check(const std::string& who, Clock::time_point now = Clock::now());
  View view(const std::string& who, Clock::time_point now = Clock::now());
  /// Empty when ttl_s is valid (0: the default), else the error naming it and its range.
  static std::string ttl_error(double ttl_s);

 private:
  void expire(Clock::time_point now);
  View view_locked(const std::string& who, Clock::time_point now) const;

  std::mutex mu_;
  bool held_ = false;
  std::string holder_, id_;
  Clock::time_point expires_{};
  std::uint64_t acquired_unix_ms_ = 0;
};

}  // namespace nanomrac::gateway
