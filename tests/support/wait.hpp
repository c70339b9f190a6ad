#pragma once
// Waiting in tests is waiting on an event, with a deadline: a wait that reaches its deadline
// fails and says what it waited for, how long, and what it saw last (as ROS 2's
// launch_testing WaitForTopics and pytest's wait helpers do). What the services signal is
// awaited on its signal (Stage::wait_status, Reader::wait_matched, a process's exit); what
// nobody signals — a line in a log, a file the recorder finishes, a pid in /proc — is polled,
// here only, every kPoll.
#include <chrono>
#include <cstdio>
#include <functional>
#include <string>
#include <thread>

#include <gtest/gtest.h>

namespace nanomrac::testing {

inline constexpr std::chrono::milliseconds kPoll{20};

/// Until `done()` is true, for at most `within`. Success, or a failure "waited N s for WHAT;
/// saw: SEEN()" (`seen` optional). `done` is called at least once, and once more after the
/// deadline: a condition that holds exactly at the end is not missed.
template <typename Done>
::testing::AssertionResult eventually(const std::string& what, std::chrono::milliseconds within, Done&& done,
                                      const std::function<std::string()>& seen = {}) {
  const auto end = std::chrono::steady_clock::now() + within;
  while (!done()) {
    if (std::chrono::steady_clock::now() >= end) {
      if (done()) break;
      auto f = ::testing::AssertionFailure();
      f << "waited " << std::chrono::duration<double>(within).count() << " s for " << what;
      if (seen) f << "; saw: " << seen();
      return f;
    }
    std::this_thread::sleep_for(kPoll);  // the poll of a condition nobody signals; `within` bounds it
  }
  return ::testing::AssertionSuccess();
}

}  // namespace nanomrac::testing
