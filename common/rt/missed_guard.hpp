#pragma once
// The realtime loop's missed-period guard. The MRC law and the estimator are discrete-time
// designs for the sampling period Ts = 1/fs (Section IV: the controller is discretised at
// fs = 40 kHz); a loop that skips periods (PeriodicClock's overruns: woken more than a
// period late, the missed deadlines are dropped) runs another controller than the one
// designed, and an operator must know. Of the periods elapsed over the last window — up to
// kSteps checkpoints of `step` periods (fs/10: a window of up to one second, judged from its
// first tenth) — the fraction missed,
//
//     f = missed / (ticked + missed)      (over the window),
//
// must stay at most max_fraction; over it, over() says so (the loop faults with the
// reason). max_fraction = 1 never trips. Allocation-free and lock-free: called by the RT
// thread after every tick with the clock's running counts.
#include <algorithm>
#include <array>
#include <cmath>
#include <cstdint>

namespace nanomrac::rt {

class MissedGuard {
 public:
  static constexpr int kSteps = 10;

  /// fs > 0 (Hz); max_fraction in [0, 1].
  MissedGuard(double fs, double max_fraction) noexcept
      : step_(std::max<std::uint64_t>(1, static_cast<std::uint64_t>(std::llround(fs / kSteps)))), max_(max_fraction) {}

  /// After a tick: `ticked` periods run so far, `missed` skipped so far (both running totals
  /// since the run's start). True when the window's missed fraction is over the bound.
  bool over(std::uint64_t ticked, std::uint64_t missed) noexcept {
    if (ticked % step_ != 0 || ticked == 0) return false;
    // The checkpoint kSteps back (or the run's start, while the window fills).
    const Mark from = filled_ < kSteps ? start_ : marks_[next_];
    marks_[next_] = Mark{ticked, missed};
    next_ = (next_ + 1) % kSteps;
    if (filled_ < kSteps) ++filled_;
    const std::uint64_t t = ticked - from.ticked, m = missed - from.missed;
    fraction_ = t + m == 0 ? 0.0 : static_cast<double>(m) / static_cast<double>(t + m);
    return max_ < 1.0 && fraction_ > max_;
  }
  /// The missed fraction of the last window judged (0 before the first checkpoint).
  [[nodiscard]] double fraction() const noexcept { return fraction_; }
  /// Ticks between checkpoints.
  [[nodiscard]] std::uint64_t step() const noexcept { return step_; }

 private:
  struct Mark {
    std::uint64_t ticked = 0, missed = 0;
  };
  std::uint64_t step_;
  double max_;
  Mark start_{};
  std::array<Mark, kSteps> marks_{};
  int next_ = 0, filled_ = 0;
  double fraction_ = 0.0;
};

}  // namespace nanomrac::rt
