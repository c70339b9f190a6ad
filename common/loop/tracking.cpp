#include "loop/tracking.hpp"

#include <algorithm>
#include <cmath>

namespace nanomrac::loop {

void TrackingMetrics::Acc::add(double e, double r, double ym) noexcept {
  ++n;
  sse += e * e;
  ssr += r * r;
  emax = std::max(emax, std::abs(e));
  ymax = std::max(ymax, std::abs(ym));
}

void TrackingMetrics::Acc::merge(const Acc& o) noexcept {
  n += o.n;
  sse += o.sse;
  ssr += o.ssr;
  emax = std::max(emax, o.emax);
  ymax = std::max(ymax, o.ymax);
}

TrackingStats TrackingMetrics::Acc::stats() const noexcept {
  TrackingStats s;
  s.samples = n;
  if (n == 0) return s;
  s.rmse_um = std::sqrt(sse / static_cast<double>(n));
  s.rmse_rel = ssr > 0.0 ? s.rmse_um / std::sqrt(ssr / static_cast<double>(n)) : 0.0;
  s.max_err_um = emax;
  s.max_err_rel = ymax > 0.0 ? emax / ymax : 0.0;
  return s;
}

TrackingMetrics::TrackingMetrics(std::uint64_t window_from, std::uint64_t bucket_samples)
    : window_from_(window_from), bucket_samples_(std::max<std::uint64_t>(1, bucket_samples)) {}

void TrackingMetrics::add(std::uint64_t k, double r, double ym, double y) noexcept {
  const double e = y - ym;
  all_.add(e, r, ym);
  if (k >= window_from_) window_.add(e, r, ym);
  current_.add(e, r, ym);
  if (current_.n == bucket_samples_) {
    buckets_[static_cast<std::size_t>(next_bucket_)] = current_;
    next_bucket_ = (next_bucket_ + 1) % kBuckets;
    current_ = Acc{};
  }
}

TrackingStats TrackingMetrics::sliding() const noexcept {
  Acc a = current_;
  for (const Acc& b : buckets_) a.merge(b);
  return a.stats();
}

}  // namespace nanomrac::loop
