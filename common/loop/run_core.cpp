#include "loop/run_core.hpp"

#include <algorithm>
#include <cmath>
#include <cstdio>

namespace nanomrac::loop {

namespace {
int log2_bin(std::uint64_t ns) noexcept {
  int b = 0;
  while (ns > 1 && b < 63) {
    ns >>= 1;
    ++b;
  }
  return b;
}
}  // namespace

RunCore::RunCore(const CoreConfig& core, const control::PlantParameters& theta0, const GuardLimits& guard, double fs,
                 bool timed)
    : core_(core, theta0), guard_(guard, fs), timed_(timed) {}

RunCore::Step RunCore::after_write(bool saturated, LoopSample& s, std::int64_t t0, std::int64_t t1) noexcept {
  if (saturated) {
    s.flags |= kFlagDacSaturated;
    saturations_.fetch_add(1, std::memory_order_relaxed);
  }
  if (const GuardTrip g = guard_.check(s.y, s.ym, saturated); g != GuardTrip::kNone) {
    trip_ = g;
    trip_value_ = guard_.value();
    return Step::kGuard;
  }
  if (!timed_) return Step::kOk;
  if ((s.flags & kFlagThetaApplied) && s.applied_publish_ns > 0) {
    const std::int64_t lat = t1 - s.applied_publish_ns;
    latency_hist_[log2_bin(static_cast<std::uint64_t>(std::max<std::int64_t>(0, lat)))].fetch_add(
        1, std::memory_order_relaxed);
  }
  const std::uint64_t dt = static_cast<std::uint64_t>(std::max<std::int64_t>(0, t1 - t0));
  compute_hist_[log2_bin(dt)].fetch_add(1, std::memory_order_relaxed);
  if (dt > compute_max_ns_.load(std::memory_order_relaxed)) compute_max_ns_.store(dt, std::memory_order_relaxed);
  return Step::kOk;
}

double RunCore::percentile_us(const Histogram& h, double q) noexcept {
  std::uint64_t total = 0;
  for (const auto& b : h) total += b.load(std::memory_order_relaxed);
  if (total == 0) return 0.0;
  const double want = q * static_cast<double>(total);
  std::uint64_t acc = 0;
  for (int i = 0; i < 64; ++i) {
    acc += h[i].load(std::memory_order_relaxed);
    if (static_cast<double>(acc) >= want) return std::ldexp(1.5, i) * 1e-3;  // bin centre, ns -> us
  }
  return 0.0;
}

std::string RunCore::describe(Step s, std::uint64_t k) const {
  char buf[256];
  if (s == Step::kGuard) {
    const GuardLimits& g = guard_.limits();
    if (trip_ == GuardTrip::kTrackingError)
      std::snprintf(buf, sizeof buf, "guard: tracking error |y - y_m| = %.3g um beyond %.3g um for more than %.3g ms",
                    trip_value_, g.max_error_um, g.max_error_ms);
    else if (trip_ == GuardTrip::kPosition)
      std::snprintf(buf, sizeof buf, "guard: position |y| = %.3g um beyond %.3g um", trip_value_, g.max_position_um);
    else
      std::snprintf(buf, sizeof buf, "guard: DAC saturated for %.3g ms (bound %.3g ms)", trip_value_,
                    g.max_saturation_ms);
    return std::string(buf) + " at sample " + std::to_string(k) + " (loop.guard)";
  }
  if (s == Step::kDiverged)
    return std::string(to_string(tick_result_)) + " at sample " + std::to_string(k);
  return "";
}

}  // namespace nanomrac::loop
