#pragma once
// Terminal helpers for the CLI: the progress of a long call (a run, a scan, an
// identification, a simulation) on stderr, with the time it has taken, the time it has left
// and what the caller adds (the live RMSE).
//  - on a terminal: one line redrawn in place, "label [#####     ]  42 %  1.2 s, 1.7 s left  RMSE 3.1 nm";
//  - in a pipe or a file: plain lines, one per tenth of the way ("label: 40 % after 1.2 s, 1.7 s
//    left; RMSE 3.1 nm"), so that a log holds the call's course without control characters;
//  - nothing at all for a call done within 0.5 s (terminal) or 1 s (pipe);
//  - waiting(why): what the call waits for ("no run is active"), said once per new reason.
// Not RT code: it allocates and writes.

#include <chrono>
#include <cstddef>
#include <cstdio>
#include <string>

namespace nanomrac::cli {

class ProgressBar {
 public:
  /// terminal: whether stderr is one (the default asks isatty).
  explicit ProgressBar(std::string label);
  /// delay_s: nothing before this much time has passed (< 0: 0.5 s on a terminal, 1 s in a pipe).
  ProgressBar(std::string label, bool terminal, std::FILE* to = stderr, double delay_s = -1.0);
  ~ProgressBar();
  ProgressBar(const ProgressBar&) = delete;
  ProgressBar& operator=(const ProgressBar&) = delete;
  void update(std::size_t done, std::size_t total, const std::string& extra = "");
  void waiting(const std::string& why);

 private:
  std::string label_;
  bool terminal_;
  std::FILE* to_;
  double delay_s_;
  std::chrono::steady_clock::time_point t0_ = std::chrono::steady_clock::now(), drawn_{};
  int last_percent_ = -1, last_tenth_ = 0;
  bool drawing_ = false;
  std::string last_extra_, last_wait_;
};

/// "1.2 s", "42 s", "3 min 5 s", "1 h 2 min".
std::string format_duration(double s);

}  // namespace nanomrac::cli
