// services/common/stop_signal.hpp: a service whose stop does not end within the deadline
// (stuck inside a library) exits with code 3 and says so; a second signal exits at once;
// a clean stop is untouched. Each case in a forked child that installs the handlers.
#include <sys/wait.h>
#include <unistd.h>

#include <chrono>
#include <csignal>
#include <cstdio>
#include <stdexcept>
#include <string>
#include <thread>

#include <gtest/gtest.h>

#include "stop_signal.hpp"

namespace s = nanomrac::services;

namespace {
struct Child {
  int status = -1;
  double seconds = 0;
  std::string err;
};

// Runs body() in a child with the handlers installed and stderr to a pipe; once the child
// says they are installed, the parent sends `signals` SIGTERMs (0.2 s apart: the experiment's
// spacing, a second signal after the first) and waits for the child's end.
template <class F>
Child run(F body, int signals) {
  int fd[2], ready[2];
  if (::pipe(fd) != 0 || ::pipe(ready) != 0) throw std::runtime_error("pipe");
  const auto t0 = std::chrono::steady_clock::now();
  const pid_t pid = ::fork();
  if (pid == 0) {
    ::dup2(fd[1], STDERR_FILENO);
    ::close(fd[0]);
    ::close(ready[0]);
    s::install_signal_handlers();
    (void)!::write(ready[1], "r", 1);  // the handlers are in place
    ::close(ready[1]);
    body();
    ::_exit(0);
  }
  ::close(fd[1]);
  ::close(ready[1]);
  // The first signal only once the child says its handlers are in place (a pause was not
  // enough on a loaded machine: the default action killed the child).
  char r = 0;
  if (::read(ready[0], &r, 1) != 1) throw std::runtime_error("the child ended before installing its handlers");
  ::close(ready[0]);
  for (int i = 0; i < signals; ++i) {
    ::kill(pid, SIGTERM);
    std::this_thread::sleep_for(std::chrono::milliseconds(200));  // the experiment: the signals 200 ms apart
  }
  Child c;
  ::waitpid(pid, &c.status, 0);
  c.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  char buf[512];
  for (ssize_t n; (n = ::read(fd[0], buf, sizeof buf)) > 0;) c.err.append(buf, static_cast<std::size_t>(n));
  ::close(fd[0]);
  return c;
}
}  // namespace

TEST(StopDeadline, AStopStuckPastTheDeadlineExitsWithCode3AndSaysSo) {
  // The stop flag is seen, but "shutting down" never ends (as a deadlock inside Fast DDS).
  const Child c = run(
      [] {
        while (!s::g_stop.load()) std::this_thread::sleep_for(std::chrono::milliseconds(10));  // the child's idle
        for (;;) std::this_thread::sleep_for(std::chrono::seconds(1));  // the experiment: a stop that never ends
      },
      1);
  ASSERT_TRUE(WIFEXITED(c.status)) << c.status;
  EXPECT_EQ(WEXITSTATUS(c.status), s::kExitStopStuck);
  EXPECT_GE(c.seconds, s::kStopDeadlineS);
  EXPECT_LT(c.seconds, s::kStopDeadlineS + 5.0);
  EXPECT_NE(c.err.find("not stopped 10 s after the stop signal"), std::string::npos) << c.err;
}

TEST(StopDeadline, ASecondSignalExitsAtOnce) {
  const Child c = run([] { for (;;) std::this_thread::sleep_for(std::chrono::seconds(1)); }, 2);  // never stops
  ASSERT_TRUE(WIFEXITED(c.status)) << c.status;
  EXPECT_EQ(WEXITSTATUS(c.status), s::kExitStopStuck);
  EXPECT_LT(c.seconds, 3.0);
  EXPECT_NE(c.err.find("second stop signal"), std::string::npos) << c.err;
}

TEST(StopDeadline, ACleanStopIsUntouched) {
  const Child c = run(
      [] {
        while (!s::g_stop.load()) std::this_thread::sleep_for(std::chrono::milliseconds(10));  // the child's idle
        std::this_thread::sleep_for(std::chrono::milliseconds(300));  // the experiment: a normal shutdown's work
      },
      1);
  ASSERT_TRUE(WIFEXITED(c.status)) << c.status;
  EXPECT_EQ(WEXITSTATUS(c.status), 0);
  EXPECT_TRUE(c.err.empty()) << c.err;
}
