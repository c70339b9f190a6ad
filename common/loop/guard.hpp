#pragma once
// The loop's safety guard: faults a run whose loop has lost the stage, so that the DAC
// goes to safe_u instead of a diverging loop running to the end. Three bounds, each with
// a default that the paper's experiments never reach (their largest |y - y_m| over a
// whole run: 0.56 um at 6 um amplitude, at its start; 0.22 um in payload-step, the payload
// change included) and that a destabilised loop reaches within milliseconds:
//  - tracking error: |y - y_m| > max_error_um for more than max_error_ms in total, the
//    total decaying at a quarter of real time while the error is below the bound (so an
//    oscillation that crosses the bound trips it too, a loop that is below it at least
//    80 % of the time does not);
//  - position: |y| > max_position_um (at once);
//  - saturation: the DAC saturated for longer than max_saturation_ms without a break.
// A bound of 0 switches that check off. Units: um, ms. RT-safe: check() is O(1), no
// allocation.
#include <cstdint>

namespace nanomrac::loop {

struct GuardLimits {
  double max_error_um = 2.0;
  double max_error_ms = 20.0;
  double max_position_um = 50.0;
  double max_saturation_ms = 100.0;
};
/// Throws std::invalid_argument naming the key (loop.guard.*) and its range.
void validate(const GuardLimits& g);

enum class GuardTrip { kNone, kTrackingError, kPosition, kSaturation };
const char* to_string(GuardTrip t) noexcept;

class TrackingGuard {
 public:
  TrackingGuard(const GuardLimits& g, double fs);
  /// One sample: y (um, measured), y_m (um), whether the DAC saturated.
  [[nodiscard]] GuardTrip check(double y, double ym, bool saturated) noexcept;
  /// The value that tripped it (|e| or |y| in um, or the saturated time in ms).
  [[nodiscard]] double value() const noexcept { return value_; }
  [[nodiscard]] const GuardLimits& limits() const noexcept { return g_; }

 private:
  GuardLimits g_;
  std::uint64_t error_samples_, saturation_samples_;  // the time bounds in samples
  std::uint64_t over_ = 0, saturated_ = 0;
  double ms_per_sample_;
  double value_ = 0.0;
};

}  // namespace nanomrac::loop
