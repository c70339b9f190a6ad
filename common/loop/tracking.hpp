#pragma once
// Tracking metrics of a run, e = y - y_m (y: the measured position, the ADC sample; y_m:
// the reference model's output), fed one sample at a time:
//  - the final window: samples k >= window_from (the last second of a fixed-length run,
//    the paper's Table III measure): RMSE, max |e|, both also relative (RMSE to the RMS
//    of r, max |e| to max |y_m|);
//  - the whole run (what a faulted or stopped run reports);
//  - a sliding window over the last `sliding_s` seconds, in 40 buckets, updated live
//    (runs of unlimited duration).
// add() is RT-safe (no allocation, O(1)); used by sim::run inline and by the loop
// service's publisher thread on the samples it hands to DDS.

#include <array>
#include <cstdint>
#include <limits>

namespace nanomrac::loop {

struct TrackingStats {
  std::uint64_t samples = 0;
  double rmse_um = 0.0, rmse_rel = 0.0, max_err_um = 0.0, max_err_rel = 0.0;
};

class TrackingMetrics {
 public:
  static constexpr int kBuckets = 40;
  /// window_from: first sample of the final window (UINT64_MAX: none); bucket_samples:
  /// samples per sliding-window bucket (the window is kBuckets of them).
  TrackingMetrics(std::uint64_t window_from = std::numeric_limits<std::uint64_t>::max(),
                  std::uint64_t bucket_samples = 1000);

  void add(std::uint64_t k, double r, double ym, double y) noexcept;

  [[nodiscard]] TrackingStats final_window() const noexcept { return window_.stats(); }
  [[nodiscard]] TrackingStats whole_run() const noexcept { return all_.stats(); }
  /// The last kBuckets complete buckets and the current one.
  [[nodiscard]] TrackingStats sliding() const noexcept;

 private:
  struct Acc {
    std::uint64_t n = 0;
    double sse = 0.0, ssr = 0.0, emax = 0.0, ymax = 0.0;
    void add(double e, double r, double ym) noexcept;
    void merge(const Acc& o) noexcept;
    [[nodiscard]] TrackingStats stats() const noexcept;
  };
  std::uint64_t window_from_, bucket_samples_;
  Acc window_, all_, current_;
  std::array<Acc, kBuckets> buckets_{};
  int next_bucket_ = 0;
};

}  // namespace nanomrac::loop
