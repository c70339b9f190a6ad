#pragma once
// Adaptive harmonic feedforward (adaptive feedforward cancellation) for periodic scans:
// nanomrac's answer to the tracking error the linear MRC cannot remove, the periodic
// hysteresis disturbance of a triangle scan (odd harmonics of fr).
//
// The law tracks r' = r + sum_k Re(C_k e^{j w_k t}), w_k = (2k - 1) 2 pi fr. Since the MRC
// makes T = Wm, a correction C_k moves y by Wm(j w_k) C_k, so each phasor is adapted
// against the tracking error e = y - Wm r (y_m of the unmodified reference):
//   C_k <- C_k - mu 2 h_gain e e^{-j w_k t} / Wm(j w_k)
// which, averaged over a period, is dC_k/dt = -mu (C_k + D_k / Wm(j w_k)): each harmonic
// of the disturbance D_k is cancelled with time constant 1/mu (per sample mu h). The
// phasors rotate by a precomputed e^{j w_k h} per sample (no trig on the RT path).
// RT contract: step() never allocates or throws.

#include <array>
#include <complex>

#include "control/transfer_function.hpp"

namespace nanomrac::control {

class HarmonicFeedforward {
 public:
  static constexpr int kMaxHarmonics = 16;
  /// The least |Wm(j w_k)| a harmonic may have (refused below it, naming it): where the
  /// reference model passes under 1 %, a phasor would need over 100 times the disturbance.
  static constexpr double kMinWm = 0.01;

  /// fr: fundamental (Hz); harmonics: number of odd harmonics, from `first` (1: the
  /// fundamental, 3: leave it to the MRC and the estimator) on; rate: mu (1/s); Wm: the
  /// reference model; h: sample period (s). Throws on bad values, and on a harmonic where
  /// |Wm| < kMinWm.
  HarmonicFeedforward(double fr_hz, int harmonics, double rate, const TransferFunction& Wm, double h,
                      int first = 1);

  /// Correction to add to r at the current sample, then adapts with this sample's
  /// tracking error e = y - y_m (um) and advances one sample.
  double step(double e) noexcept;
  [[nodiscard]] double correction() const noexcept;
  [[nodiscard]] int harmonics() const noexcept { return n_; }
  [[nodiscard]] std::complex<double> phasor(int k) const noexcept { return c_[k]; }

 private:
  int n_;
  double gain_;  // 2 mu h
  unsigned count_ = 0;
  std::array<std::complex<double>, kMaxHarmonics> c_{}, rot_{}, p_{}, inv_wm_{};
};

}  // namespace nanomrac::control
