// Prints the digital twin's calibration curve: low-frequency gain against amplitude,
// measured as in Fig. 4 with a 10 Hz sine on the open-loop twin (noise, quantisation and
// limits off), next to the play operators' describing gain G(A), plus one hysteresis
// loop (y against u_a) at 50 V.
// Run: build/bin/twin_gain_curve [loop.csv]
#include <algorithm>
#include <cmath>
#include <cstdio>
#include <fstream>

#include "twin/twin.hpp"

namespace nt = nanomrac::twin;

static nt::TwinParams quiet() {
  nt::TwinParams p;
  p.noise_white_nm = p.noise_coloured_nm = 0.0;
  p.adc_bits = p.dac_bits = 32;
  p.adc_range_v = p.dac_range_v = p.amp_limit_v = 1e3;
  return p;
}

int main(int argc, char** argv) {
  const nt::TwinParams p = quiet();
  const nt::PiezoHysteresis h(p.hysteresis, 1.0 / p.fs_hz);
  std::printf("| amplitude (V) | measured gain / small-signal | describing gain G(A) | b0/a0 (um/V), no payload |\n");
  std::printf("|---|---|---|---|\n");
  for (double a : {0.1, 1.0, 3.0, 10.0, 23.0, 37.0, 50.0, 75.0, 100.0, 150.0}) {
    nt::DigitalTwin twin(p);
    const int fs = 40000, period = fs / 10;
    double lo = 1e300, hi = -1e300;
    for (int k = 0; k < 8 * period; ++k) {
      (void)twin.read_adc();
      twin.write_dac(a * std::sin(2 * M_PI * 10.0 * k / fs));
      if (k >= 7 * period) {
        lo = std::min(lo, twin.true_position());
        hi = std::max(hi, twin.true_position());
      }
    }
    const double g = (hi - lo) / (2.0 * a) / p.before.dc_gain();
    std::printf("| %g | %.4f | %.4f | %.4f |\n", a, g, h.describing_gain(a), g * p.before.dc_gain());
  }
  if (argc > 1) {
    std::ofstream f(argv[1]);
    f << "u_a_v,y_um\n";
    nt::DigitalTwin twin(p);
    for (int k = 0; k < 3 * 4000; ++k) {
      (void)twin.read_adc();
      twin.write_dac(50.0 * std::sin(2 * M_PI * 10.0 * k / 40000.0));
      if (k >= 2 * 4000) f << twin.amplifier_voltage() << ',' << twin.true_position() << '\n';
    }
    std::printf("hysteresis loop at 50 V, 10 Hz written to %s\n", argv[1]);
  }
  return 0;
}
