#pragma once
// The twin's calibration measurement (docs/validation.md), shared by its test and the
// twin_gain_curve printer: a 10 Hz sine of amplitude A (V at the amplifier output) on the
// open-loop twin with noise, quantisation and limits off; the position's peak-to-peak over
// the input's during the 8th period, relative to the small-signal b0/a0.
#include <algorithm>
#include <cmath>

#include "twin/twin.hpp"

namespace nanomrac::testing {

/// TwinParams with noise, quantisation and limits out of the way.
inline twin::TwinParams quiet_twin() {
  twin::TwinParams p;
  p.noise_white_nm = p.noise_coloured_nm = 0.0;
  p.adc_bits = p.dac_bits = 32;
  p.adc_range_v = p.dac_range_v = p.amp_limit_v = 1e3;
  return p;
}

inline double measured_gain(const twin::TwinParams& p, double amplitude_v) {
  twin::DigitalTwin tw(p);
  const int fs = 40000, period = fs / 10;
  double lo = 1e300, hi = -1e300;
  for (int k = 0; k < 8 * period; ++k) {
    (void)tw.read_adc();
    tw.write_dac(amplitude_v * std::sin(2 * M_PI * 10.0 * k / fs));
    if (k >= 7 * period) {
      lo = std::min(lo, tw.true_position());
      hi = std::max(hi, tw.true_position());
    }
  }
  return (hi - lo) / (2.0 * amplitude_v) / p.before.dc_gain();
}

}  // namespace nanomrac::testing
