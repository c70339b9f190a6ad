#pragma once
// Child processes for integration tests: spawn a binary with arguments and extra
// environment, output to a log file; signal it; wait with a timeout. The destructor
// kills what is still running, so a failing test leaves nothing behind.

#include <chrono>
#include <optional>
#include <string>
#include <vector>

namespace nanomrac::testing {

class Process {
 public:
  Process(const std::string& exe, const std::vector<std::string>& args, const std::vector<std::string>& env,
          const std::string& log_path);
  ~Process();
  Process(const Process&) = delete;
  Process& operator=(const Process&) = delete;

  void signal(int sig);
  /// Exit code (128 + signal when killed), or nullopt on timeout.
  std::optional<int> wait(std::chrono::milliseconds timeout);
  [[nodiscard]] bool running();
  [[nodiscard]] int pid() const { return pid_; }

 private:
  int pid_ = -1;
  std::optional<int> status_;
};

/// The whole content of a file ("" when missing).
std::string read_file(const std::string& path);

}  // namespace nanomrac::testing
