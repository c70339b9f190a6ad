#include "lease.hpp"

#include <cmath>
#include <cstdio>

#include "lab/convert.hpp"

namespace nanomrac::gateway {

namespace {
std::string seconds(double s) {
  char b[32];
  std::snprintf(b, sizeof b, "%.1f s", s);
  return b;
}
}  // namespace

std::string LeaseManager::ttl_error(double ttl_s) {
  if (ttl_s == 0.0) return {};
  if (!std::isfinite(ttl_s) || ttl_s < kMinTtlS || ttl_s > kMaxTtlS)
    return "ttl_s = " + std::to_string(ttl_s) + " is out of range [1, 3600] s (0: 30 s)";
  return {};
}

void LeaseManager::expire(Clock::time_point now) {
  if (held_ && now >= expires_) {
    held_ = false;
    holder_.clear();
    id_.clear();
  }
}

LeaseManager::View LeaseManager::view_locked(const std::string& who, Clock::time_point now) const {
  View v;
  v.held = held_;
  if (!held_) return v;
  v.holder = holder_;
  if (who == holder_) v.lease_id = id_;
  v.expires_in_s = std::chrono::duration<double>(expires_ - now).count();
  v.acquired_unix_ms = acquired_unix_ms_;
  return v;
}

LeaseManager::Result LeaseManager::acquire(const std::string& who, double ttl_s, Clock::time_point now) {
  if (auto e = ttl_error(ttl_s); !e.empty()) return {false, e, {}};
  const double ttl = ttl_s == 0.0 ? kDefaultTtlS : ttl_s;
  std::lock_guard lk(mu_);
  expire(now);
  if (held_ && holder_ != who)
    return {false, "the operator lease is held by '" + holder_ + "' for " +
                       seconds(std::chrono::duration<double>(expires_ - now).count()) + " more",
            view_locked(who, now)};
  if (!held_) {
    held_ = true;
    holder_ = who;
    id_ = lab::random_hex_id();
    acquired_unix_ms_ = static_cast<std::uint64_t>(
        std::chrono::duration_cast<std::chrono::milliseconds>(std::chrono::system_clock::now().time_since_epoch())
            .count());
  }
  // Acquiring a lease one holds already extends it (the same id): a retried acquire is safe.
  expires_ = now + std::chrono::duration_cast<Clock::duration>(std::chrono::duration<double>(ttl));
  return {true, {}, view_locked(who, now)};
}

LeaseManager::Result LeaseManager::renew(const std::string& who, const std::string& lease_id, double ttl_s,
                                         Clock::time_point now) {
  if (auto e = ttl_error(ttl_s); !e.empty()) return {false, e, {}};
  const double ttl = ttl_s == 0.0 ? kDefaultTtlS : ttl_s;
  std::lock_guard lk(mu_);
  expire(now);
  if (!held_ || holder_ != who || lease_id != id_)
    return {false, held_ ? "the operator lease is held by '" + holder_ + "', not by this lease id"
                         : "the lease has expired or was released or broken: acquire it again",
            view_locked(who, now)};
  expires_ = now + std::chrono::duration_cast<Clock::duration>(std::chrono::duration<double>(ttl));
  return {true, {}, view_locked(who, now)};
}

LeaseManager::Result LeaseManager::release(const std::string& who, const std::string& lease_id, Clock::time_point now) {
  std::lock_guard lk(mu_);
  expire(now);
  if (!held_) return {true, {}, view_locked(who, now)};  // nothing to release: done
  if (holder_ != who || lease_id != id_)
    return {false, "the operator lease is held by '" + holder_ + "', not by this lease id", view_locked(who, now)};
  held_ = false;
  holder_.clear();
  id_.clear();
  return {true, {}, view_locked(who, now)};
}

LeaseManager::Result LeaseManager::break_lease(Clock::time_point now) {
  std::lock_guard lk(mu_);
  expire(now);
  View broken = view_locked("", now);
  held_ = false;
  holder_.clear();
  id_.clear();
  return {true, {}, broken};
}

std::string LeaseManager::check(const std::string& who, Clock::time_point now) {
  std::lock_guard lk(mu_);
  expire(now);
  if (!held_) return "no client holds the operator lease: acquire it first (mrac lab lease acquire)";
  if (holder_ != who)
    return "the operator lease is held by '" + holder_ + "' for " +
           seconds(std::chrono::duration<double>(expires_ - now).count()) + " more";
  return {};
}

LeaseManager::View LeaseManager::view(const std::string& who, Clock::time_point now) {
  std::lock_guard lk(mu_);
  expire(now);
  return view_locked(who, now);
}

}  // namespace nanomrac::gateway
