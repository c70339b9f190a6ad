#pragma once
// The crash supervisor of every nanomrac daemon (issue 18: "the loop process survives
// discovery storms — reproduce the assertion, contain it").
//
// Fast DDS 2.9.1 as Debian builds it keeps its assertions, and one of them is reachable from
// the network: PDP::check_remote_participant_liveliness asserts `GUID_t::unknown() !=
// remote_participant->m_guid` when a remote participant's lease check runs just as that
// participant is removed (a goodbye or an expired lease). Any process that can send discovery
// packets to a service can make it happen: participants that come and go announcing a lease of
// a few milliseconds abort a service within a minute (tests/bench/discovery_churn.cpp, beside a
// secured stack too — discovery precedes authentication). The abort is inside the library and
// cannot be caught; upstream's release builds compile the check out and go on.
//
// So the daemon is its own supervisor: supervise() forks before any thread or DDS entity
// exists; the parent keeps no DDS and no sockets, and restarts the service when it dies of a
// signal it did not send (SIGABRT, SIGSEGV, the OOM killer's SIGKILL), at most kMaxRestarts
// times within kRestartWindow, logging each with the signal. The child dies with its parent
// (PR_SET_PDEATHSIG), so a SIGKILL of the daemon's pid kills both, as before; SIGINT/SIGTERM
// and the other catchable signals are passed on, and the parent exits with the child's code.
// As tini and dumb-init do, the service runs in a process group of its own, so that a
// terminal's Ctrl-C or a kill of the daemon's group reaches it once, through the supervisor;
// SIGTSTP stops the service (SIGSTOP) and then the supervisor, SIGCONT continues both.
// SIGSTOP itself cannot be caught: it stops the supervisor only. What a restart costs is the
// Recovery behaviour: a run in progress ends lost (the plant leaves it, the gateway reports it
// with the reason) and the restarted service is back at once, configured as at its start.
// --no-supervise (or NANOMRAC_SUPERVISE=0) runs the service without it (a debugger, a
// supervisor of one's own, the one-shot `mrac-loop --run`).

#include <sys/prctl.h>
#include <sys/wait.h>
#include <unistd.h>

#include <cerrno>
#include <chrono>
#include <csignal>
#include <cstdlib>
#include <cstring>
#include <deque>
#include <string>
#include <thread>

#include <spdlog/spdlog.h>

namespace nanomrac::services {

inline constexpr int kMaxRestarts = 20;  // a crash loop (200 ms apart) gives up in 4 s
inline constexpr std::chrono::seconds kRestartWindow{60};
/// The exit code by which a supervised service asks to be started again with a new DDS
/// participant (service_main.hpp: Renewal, a secured pair that never authenticated).
inline constexpr int kExitRenew = 75;

namespace detail {
inline bool g_supervised = false;                  // in the supervised child
inline volatile std::sig_atomic_t g_child = 0;     // the service's pid, for the handler
inline volatile std::sig_atomic_t g_stopping = 0;  // a stop signal was passed on
inline void pass_on(int sig) {
  const pid_t c = static_cast<pid_t>(g_child);
  if (sig == SIGINT || sig == SIGTERM || sig == SIGHUP || sig == SIGQUIT) g_stopping = 1;
  if (c <= 0) return;
  if (sig == SIGTSTP) {
    ::kill(c, SIGSTOP);
    ::kill(::getpid(), SIGSTOP);
    return;
  }
  ::kill(c, sig);
}
inline constexpr int kPassedOn[] = {SIGINT, SIGTERM, SIGHUP, SIGQUIT, SIGUSR1, SIGUSR2, SIGTSTP, SIGCONT};
}  // namespace detail

/// Whether this process is a supervised service (supervise() returned in the child).
inline bool supervised() { return detail::g_supervised; }

/// Whether to supervise: not with --no-supervise, nor with NANOMRAC_SUPERVISE=0.
inline bool supervision_wanted(bool no_supervise) {
  if (no_supervise) return false;
  const char* e = std::getenv("NANOMRAC_SUPERVISE");
  return e == nullptr || std::string(e) != "0";
}

/// Returns in the service's process (the child) when supervising, or at once when not; the
/// supervising parent never returns: it exits with the service's exit code (128 + signal when
/// the last one died of a signal and was not restarted). Call it before anything starts a
/// thread or opens a socket (right after the command line is parsed).
inline void supervise(const char* name, bool wanted) {
  if (!wanted) return;
  const pid_t supervisor = ::getpid();
  struct sigaction sa{};
  sa.sa_handler = detail::pass_on;
  sigemptyset(&sa.sa_mask);
  for (int sig : detail::kPassedOn) sigaction(sig, &sa, nullptr);
  std::deque<std::chrono::steady_clock::time_point> restarts, renewals;
  for (;;) {
    // The child is told how often it was renewed lately (Renewal: at most 3 in 10 min, so
    // that a peer that never authenticates — a stranger too — cannot restart it forever).
    while (!renewals.empty() && std::chrono::steady_clock::now() - renewals.front() > std::chrono::minutes(10))
      renewals.pop_front();
    ::setenv("NANOMRAC_RENEWALS", std::to_string(renewals.size()).c_str(), 1);
    const pid_t c = ::fork();
    if (c < 0) {
      spdlog::warn("{}: cannot fork its supervised process ({}): running unsupervised", name, std::strerror(errno));
      for (int sig : detail::kPassedOn) signal(sig, SIG_DFL);
      return;
    }
    if (c == 0) {
      ::prctl(PR_SET_PDEATHSIG, SIGKILL);
      if (::getppid() != supervisor) ::_exit(1);  // the supervisor died before the prctl
      ::setpgid(0, 0);
      for (int sig : detail::kPassedOn) signal(sig, SIG_DFL);
      detail::g_supervised = true;
      return;
    }
    ::setpgid(c, c);  // also here: whichever of the two runs first
    detail::g_child = c;
    if (detail::g_stopping) ::kill(c, SIGTERM);  // a stop that came before the child's pid was known
    int status = 0;
    while (::waitpid(c, &status, 0) < 0 && errno == EINTR) {
    }
    detail::g_child = 0;
    const bool renew = WIFEXITED(status) && WEXITSTATUS(status) == kExitRenew && !detail::g_stopping;
    if (WIFEXITED(status) && !renew) std::exit(WEXITSTATUS(status));
    const int sig = renew ? 0 : WTERMSIG(status);
    if (detail::g_stopping) std::exit(128 + sig);
    const auto now = std::chrono::steady_clock::now();
    while (!restarts.empty() && now - restarts.front() > kRestartWindow) restarts.pop_front();
    if (renew) {
      // Asked for (a peer it needs never authenticated with its participant): started again
      // at once, counted with the crashes so that a renewal loop ends too.
      if (static_cast<int>(restarts.size()) >= kMaxRestarts) {
        spdlog::error("{}: the service (pid {}) asked to be renewed for the {}th time within {} s: not restarted",
                      name, c, kMaxRestarts + 1, kRestartWindow.count());
        std::exit(kExitRenew);
      }
      restarts.push_back(now);
      renewals.push_back(now);
      spdlog::warn("{}: the service (pid {}) asked for a new DDS participant: starting it again (restart {} of at "
                   "most {} within {} s)",
                   name, c, restarts.size(), kMaxRestarts, kRestartWindow.count());
      continue;
    }
    if (static_cast<int>(restarts.size()) >= kMaxRestarts) {
      spdlog::error("{}: the service (pid {}) died of signal {} ({}), its {}th death within {} s: not restarted", name,
                    c, sig, ::strsignal(sig), kMaxRestarts + 1, kRestartWindow.count());
      std::exit(128 + sig);
    }
    restarts.push_back(now);
    spdlog::error("{}: the service (pid {}) died of signal {} ({}){}: restarting it (restart {} of at most {} within "
                  "{} s)",
                  name, c, sig, ::strsignal(sig),
                  sig == SIGABRT ? ", e.g. Fast DDS 2.9's discovery assertion (services/common/supervise.hpp)" : "",
                  restarts.size(), kMaxRestarts, kRestartWindow.count());
    std::this_thread::sleep_for(std::chrono::milliseconds(200));
    if (detail::g_stopping) std::exit(128 + sig);
  }
}

}  // namespace nanomrac::services
