#pragma once
// A service's liveness as a file, for container healthchecks (docker-compose's
// `healthcheck: mrac health FILE`) and anything else that cannot join the DDS domain.
//
// The service's main thread rewrites the file (write to FILE.tmp, rename: a reader never
// sees half a line) on every lifecycle change and at least once a second, as one line:
//
//   nanomrac-health 1 <service> <state> <unix time, ms> <pid> <reason ...>
//
// <state> is the lifecycle state's name (unconfigured, inactive, active, fault, finalized).
// A reader judges it healthy when the line is at most max_age old (the service's main
// thread is spinning) and the state is neither fault nor finalized. Nothing here runs on
// the RT thread.
#include <chrono>
#include <cstdint>
#include <optional>
#include <string>

namespace nanomrac::health {

struct Entry {
  std::string service, state, reason;
  std::int64_t unix_ms = 0;
  long pid = 0;
};

/// The line for an entry (without the newline), reasons flattened to one line.
[[nodiscard]] std::string format(const Entry& e);
/// Parses a line of format(); nullopt if it is not one (the message says why).
[[nodiscard]] std::optional<Entry> parse(const std::string& line, std::string* why = nullptr);

/// Writes the file for one service; update() is cheap when nothing is due.
class Writer {
 public:
  /// An empty path writes nothing (the default: no --health-file).
  Writer(std::string path, std::string service);
  /// Rewrites the file when the state or reason changed or `every` has passed.
  void update(const std::string& state, const std::string& reason,
              std::chrono::milliseconds every = std::chrono::milliseconds(1000));
  /// Removes the file (at a clean exit: a stopped service is not healthy).
  void remove();
  [[nodiscard]] const std::string& path() const noexcept { return path_; }

 private:
  std::string path_, service_, state_, reason_;
  std::chrono::steady_clock::time_point next_{};
  bool warned_ = false;
};

struct Verdict {
  bool healthy = false;
  std::string message;  // "<service> <state> (reason), written 0.4 s ago" or why not healthy
};

/// Reads and judges the file at `path` against `max_age` and the clock `now_ms` (unix ms).
[[nodiscard]] Verdict check(const std::string& path, std::chrono::milliseconds max_age, std::int64_t now_ms);
[[nodiscard]] std::int64_t unix_ms_now();

}  // namespace nanomrac::health
