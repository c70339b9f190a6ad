#pragma once
// SIGINT/SIGTERM for the services: the first one sets a flag that the main loop polls for a
// clean stop, and arms a deadline. A clean stop takes well under a second (the run summary
// published, files closed); a stop that has not ended kStopDeadlineS seconds later is stuck
// (seen: Fast DDS 2.9 with DDS Security can deadlock inside the library when a peer leaves
// while a secured writer sends, docs/security.md), and the process exits with code 3,
// saying so on stderr, instead of hanging its supervisor. A second signal exits at once.
// Async-signal-safe: an atomic flag, alarm(), write(), _exit().

#include <unistd.h>

#include <atomic>
#include <csignal>

namespace nanomrac::services {

/// Set by SIGINT/SIGTERM.
inline std::atomic<bool> g_stop{false};

inline constexpr unsigned kStopDeadlineS = 10;
inline constexpr int kExitStopStuck = 3;

inline void install_signal_handlers() {
  struct sigaction sa{};
  sa.sa_handler = [](int) {
    if (g_stop.exchange(true)) {
      static const char again[] = "nanomrac: second stop signal: exiting now\n";
      (void)!::write(STDERR_FILENO, again, sizeof again - 1);
      ::_exit(kExitStopStuck);
    }
    ::alarm(kStopDeadlineS);
  };
  sigemptyset(&sa.sa_mask);
  sigaction(SIGINT, &sa, nullptr);
  sigaction(SIGTERM, &sa, nullptr);
  struct sigaction al{};
  al.sa_handler = [](int) {
    static const char msg[] =
        "nanomrac: not stopped 10 s after the stop signal (stuck, e.g. inside Fast DDS): exiting with code 3\n";
    (void)!::write(STDERR_FILENO, msg, sizeof msg - 1);
    ::_exit(kExitStopStuck);
  };
  sigemptyset(&al.sa_mask);
  sigaction(SIGALRM, &al, nullptr);
}

}  // namespace nanomrac::services
