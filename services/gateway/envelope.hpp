#pragma once
// The web panel's decimation (issue 23): a min/max envelope of a block of samples, so that
// 40 kHz data draws at screen rate. One envelope per SampleBlock (200 samples, 5 ms at 40
// kHz): for each channel — r, y, y_m and the tracking error e = y - y_m (the paper's e_1,
// Fig. 11) — the least and the greatest value over the block's samples. A client merges
// envelopes into pixel columns (the min of the mins, the max of the maxes), which loses no
// extreme: a column's band contains every sample of its time span. Pure; no allocation.
#include <algorithm>
#include <array>
#include <cstdint>
#include <limits>

namespace nanomrac::gateway {

struct Envelope {
  enum Channel { kR = 0, kY = 1, kYm = 2, kE = 3 };
  static constexpr int kChannels = 4;
  std::uint64_t first_k = 0;
  std::uint32_t count = 0;  // samples folded in (0: empty)
  std::array<double, kChannels> lo{}, hi{};

  /// Folds sample k in (samples in increasing k; the first one sets first_k).
  void add(std::uint64_t k, double r, double y, double ym) noexcept {
    const std::array<double, kChannels> v{r, y, ym, y - ym};
    if (count == 0) {
      first_k = k;
      lo = v;
      hi = v;
    } else {
      for (int c = 0; c < kChannels; ++c) {
        lo[c] = std::min(lo[c], v[c]);
        hi[c] = std::max(hi[c], v[c]);
      }
    }
    ++count;
  }
  /// The envelope of both (this one's span first).
  void merge(const Envelope& o) noexcept {
    if (o.count == 0) return;
    if (count == 0) {
      *this = o;
      return;
    }
    for (int c = 0; c < kChannels; ++c) {
      lo[c] = std::min(lo[c], o.lo[c]);
      hi[c] = std::max(hi[c], o.hi[c]);
    }
    count += o.count;
  }
};

/// The envelope of `count` samples from first_k (the arrays of a SampleBlock).
inline Envelope envelope_of(std::uint64_t first_k, std::uint32_t count, const double* r, const double* y,
                            const double* ym) noexcept {
  Envelope e;
  for (std::uint32_t i = 0; i < count; ++i) e.add(first_k + i, r[i], y[i], ym[i]);
  return e;
}

}  // namespace nanomrac::gateway
