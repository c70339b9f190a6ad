// The reference for mrac-loop's realtime mode: a bare 40 kHz timer loop with the same RT
// bootstrap and clock, doing nothing per tick. Prints the wake-up lateness histogram
// (same bins as LoopStatus) and the overruns.
// Run: build/bin/bare_timer [seconds=60] [priority=80] [cpu=1] [spin_us=0]
#include <array>
#include <cstdio>
#include <cstdlib>

#include "rt/rt_bootstrap.hpp"

int main(int argc, char** argv) {
  const double seconds = argc > 1 ? std::atof(argv[1]) : 60.0;
  nanomrac::rt::RtOptions o;
  o.priority = argc > 2 ? std::atoi(argv[2]) : 80;
  o.cpu = argc > 3 ? std::atoi(argv[3]) : 1;
  const nanomrac::rt::RtReport rep = nanomrac::rt::apply(o);
  for (const auto& w : rep.warnings) std::fprintf(stderr, "warning: %s\n", w.c_str());
  const long spin_ns = argc > 4 ? static_cast<long>(std::atof(argv[4]) * 1000) : 0;
  nanomrac::rt::PeriodicClock clock(25000, spin_ns);
  const long n = static_cast<long>(seconds * 40000);
  std::array<unsigned long, 8> hist{};
  static constexpr double kEdges[7] = {1, 2, 5, 10, 25, 50, 100};
  long late_gt_period = 0;
  clock.start();
  for (long k = 0; k < n; ++k) {
    const double us = static_cast<double>(clock.wait()) * 1e-3;
    int b = 7;
    for (int i = 0; i < 7; ++i)
      if (us < kEdges[i]) {
        b = i;
        break;
      }
    ++hist[b];
    if (us > 25.0) ++late_gt_period;
  }
  std::printf("{\"ticks\": %lu, \"overruns\": %lu, \"late_gt_period\": %ld, \"late_hist\": [", clock.ticks(),
              clock.overruns(), late_gt_period);
  for (int i = 0; i < 8; ++i) std::printf("%s%lu", i ? ", " : "", hist[i]);
  std::printf("], \"fifo\": %s}\n", rep.fifo ? "true" : "false");
  return 0;
}
