#include "control/harmonic_feedforward.hpp"

#include <cmath>
#include <cstdio>
#include <numbers>
#include <stdexcept>
#include <string>

namespace nanomrac::control {

HarmonicFeedforward::HarmonicFeedforward(double fr, int harmonics, double rate, const TransferFunction& Wm, double h,
                                         int first)
    : n_(harmonics), gain_(2.0 * rate * h) {
  if (!(fr > 0.0) || !std::isfinite(fr))
    throw std::invalid_argument("harmonic feedforward fundamental = " + std::to_string(fr) + " Hz must be > 0");
  if (harmonics < 1 || harmonics > kMaxHarmonics)
    throw std::invalid_argument("harmonic feedforward harmonics = " + std::to_string(harmonics) +
                                " is out of range [1, " + std::to_string(kMaxHarmonics) + "]");
  if (!(rate > 0.0) || !std::isfinite(rate) || rate * h > 0.01)
    throw std::invalid_argument("harmonic feedforward rate = " + std::to_string(rate) +
                                " 1/s is out of range: it must be > 0 and below 0.01 fs");
  if (first < 1 || first % 2 == 0)
    throw std::invalid_argument("harmonic feedforward first harmonic = " + std::to_string(first) + " must be odd and >= 1");
  for (int k = 0; k < n_; ++k) {
    const int order = first + 2 * k;
    const double f = order * fr;
    if (!(f < 0.5 / h)) throw std::invalid_argument("harmonic " + std::to_string(order) + " is above Nyquist");
    const double w = 2.0 * std::numbers::pi * f;
    const double wm = std::abs(Wm(std::complex<double>(0.0, w)));
    if (!(wm >= kMinWm)) {
      // Its phasor would have to be over 1/kMinWm times the disturbance it cancels, and that far
      // beyond the reference model's band the loop is no longer Wm (the stage's modes the design
      // does not model): the adaptation goes astray (200 Hz with 8 harmonics diverged in 28 ms).
      char b[320];
      std::snprintf(b, sizeof b,
                    "harmonic feedforward: harmonic %d (%.0f Hz) is where the reference model passes |Wm| = %.2g, "
                    "below %.2g: it cannot be cancelled through the loop; %d harmonic(s) from harmonic %d at %.6g Hz "
                    "(loop.harmonics), or a lower line rate",
                    order, f, wm, kMinWm, k, first, fr);
      throw std::invalid_argument(b);
    }
    rot_[k] = std::polar(1.0, w * h);
    p_[k] = 1.0;
    inv_wm_[k] = 1.0 / Wm(std::complex<double>(0.0, w));
  }
}

double HarmonicFeedforward::correction() const noexcept {
  double c = 0.0;
  for (int k = 0; k < n_; ++k) c += (c_[k] * p_[k]).real();
  return c;
}

double HarmonicFeedforward::step(double e) noexcept {
  const double out = correction();
  for (int k = 0; k < n_; ++k) {
    c_[k] -= gain_ * e * std::conj(p_[k]) * inv_wm_[k];
    p_[k] *= rot_[k];
  }
  if ((++count_ & 255u) == 0)  // keep the unit phasors on the circle (drift ~1e-16 per sample)
    for (int k = 0; k < n_; ++k) p_[k] /= std::abs(p_[k]);
  return out;
}

}  // namespace nanomrac::control
