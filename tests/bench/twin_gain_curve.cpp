// Prints the digital twin's calibration curve: low-frequency gain against amplitude,
// measured as in Fig. 4 with a 10 Hz sine on the open-loop twin (noise, quantisation and
// limits off), next to the play operators' describing gain G(A), plus one hysteresis
// loop (y against u_a) at 50 V.
// Run: build/bin/twin_gain_curve [loop.csv]
#include <algorithm>
#include <cmath>
#include <cstdio>
#include <fstream>

#include "support/twin_gain.hpp"
#include "twin/twin.hpp"

namespace nt = nanomrac::twin;

int main(int argc, char** argv) {
  const nt::TwinParams p = nanomrac::testing::quiet_twin();
  const nt::PiezoHysteresis h(p.hysteresis, 1.0 / p.fs_hz);
  std::printf("| amplitude (V) | measured gain / small-signal | describing gain G(A) | b0/a0 (um/V), no payload |\n");
  std::printf("|---|---|---|---|\n");
  for (double a : {0.1, 1.0, 3.0, 10.0, 23.0, 37.0, 50.0, 75.0, 100.0, 150.0}) {
    const double g = nanomrac::testing::measured_gain(p, a);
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
