#pragma once
// What an image says about the sample: the pitch of a calibration grating (lines across the
// fast axis), the standard check of a scanner's lateral calibration.
//
// Per row: the row's plane removed (a least-squares line of height against x), the mid-level
// between its lower and upper quartiles as the threshold, and each rising edge located where
// the profile crosses it (linear interpolation between the two pixels), counted only after the
// profile has gone below mid - d and then above mid + d, d a quarter of the quartiles' distance
// (noise at the threshold makes no edge of its own). The edges' positions against their period
// index (from the median spacing: a missed edge does not shift the count) give the row's pitch
// as a least-squares slope, fitted again without the edges more than an eighth of a period off
// the first line (a sliver of a line at an image's border, where a turnaround distorts it); the
// image's pitch is the mean over rows with at least three edges, weighted by their edges. NaN
// when no row has three.
#include <cmath>
#include <cstdint>
#include <limits>
#include <vector>

#include "scan/image.hpp"

namespace nanomrac::scan {

struct PitchResult {
  double pitch_um = 0.0;   // NaN: not measurable
  int rows = 0, edges = 0; // rows and edges it rests on
};

/// The grating pitch of `im` (pixel p of a row at x0_um + (p + 1/2) pixel_um).
PitchResult grating_pitch(const Image& im, double x0_um, double pixel_um);

/// Settling time (s) of signal x (one value per sample at fs) to `target` within +-band, from
/// sample `from` on: the time from `from` to the first sample after which every sample stays
/// within the band (0 if all do); NaN if the last sample is outside it (never settled) or
/// `from` is beyond the signal.
double settle_time_s(const std::vector<double>& x, std::size_t from, double target, double band, double fs);

/// The same, sample by sample (the loop's publisher, without keeping the signal): add every
/// sample k of x in order; time_s() is settle_time_s of what was added. RT-safe.
class Settling {
 public:
  Settling(std::uint64_t from, double target, double band) noexcept : from_(from), target_(target), band_(band) {}
  void add(std::uint64_t k, double x) noexcept {
    n_ = k + 1;
    if (k < from_) return;
    if (!(std::abs(x - target_) <= band_)) last_out_ = k, out_ = true;
  }
  [[nodiscard]] double time_s(double fs) const noexcept {
    if (from_ >= n_ || (out_ && last_out_ + 1 == n_)) return std::numeric_limits<double>::quiet_NaN();
    return out_ ? static_cast<double>(last_out_ + 1 - from_) / fs : 0.0;
  }

 private:
  std::uint64_t from_, n_ = 0, last_out_ = 0;
  double target_, band_;
  bool out_ = false;
};

}  // namespace nanomrac::scan
