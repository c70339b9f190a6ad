#include "loop/guard.hpp"

#include "control/mrc_design.hpp"

#include <cmath>
#include <stdexcept>
#include <string>

namespace nanomrac::loop {

void validate(const GuardLimits& g) {
  auto range = [](const char* key, double v, double hi, const char* unit) {
    if (!(v >= 0.0) || !(v <= hi))
      throw std::invalid_argument(std::string("loop.guard.") + key + " = " + control::format_number(v) + " " + unit +
                                  " is out of range [0, " + control::format_number(hi) + "] (0: off)");
  };
  range("max_error_um", g.max_error_um, 1000.0, "um");
  range("max_error_ms", g.max_error_ms, 60000.0, "ms");
  range("max_position_um", g.max_position_um, 1000.0, "um");
  range("max_saturation_ms", g.max_saturation_ms, 60000.0, "ms");
}

const char* to_string(GuardTrip t) noexcept {
  switch (t) {
    case GuardTrip::kNone: return "none";
    case GuardTrip::kTrackingError: return "tracking error beyond its bound";
    case GuardTrip::kPosition: return "position beyond its bound";
    case GuardTrip::kSaturation: return "DAC saturated beyond its time bound";
  }
  return "?";
}

TrackingGuard::TrackingGuard(const GuardLimits& g, double fs)
    : g_((validate(g), g)),
      error_samples_(static_cast<std::uint64_t>(std::llround(g.max_error_ms * 1e-3 * fs))),
      saturation_samples_(static_cast<std::uint64_t>(std::llround(g.max_saturation_ms * 1e-3 * fs))),
      ms_per_sample_(1e3 / fs) {}

GuardTrip TrackingGuard::check(double y, double ym, bool saturated) noexcept {
  if (g_.max_position_um > 0.0 && !(std::abs(y) <= g_.max_position_um)) {
    value_ = std::abs(y);
    return GuardTrip::kPosition;
  }
  const double e = std::abs(y - ym);
  // over_ counts in quarter samples: +4 above the bound, -1 below.
  if (g_.max_error_um > 0.0 && e > g_.max_error_um) over_ += 4;
  else if (over_ > 0) --over_;
  if (g_.max_error_um > 0.0 && over_ > 4 * error_samples_) {
    value_ = e;
    return GuardTrip::kTrackingError;
  }
  saturated_ = saturated ? saturated_ + 1 : 0;
  if (g_.max_saturation_ms > 0.0 && saturated_ > saturation_samples_) {
    value_ = static_cast<double>(saturated_) * ms_per_sample_;
    return GuardTrip::kSaturation;
  }
  return GuardTrip::kNone;
}

}  // namespace nanomrac::loop
