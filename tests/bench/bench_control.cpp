// Control-core benchmarks: MRC law step and theta_p -> theta_c mapping.
// Run: build/bin/bench_control --benchmark_repetitions=5 --benchmark_report_aggregates_only=true
#include <cmath>

#include <benchmark/benchmark.h>

#include "control/mrc_design.hpp"
#include "control/mrc_law.hpp"

namespace nc = nanomrac::control;

static void BM_MrcLawStep(benchmark::State& state) {
  const nc::DesignSpec spec = nc::DesignSpec::paper();
  const nc::MrcDesign d = nc::design_mrc(nc::table1::kWithPayload, spec);
  const nc::ScaledTheta theta = nc::to_scaled(d.theta, d.omega_n);
  nc::MrcLaw law(nc::OutputFilter::from_spec(spec), 1.0 / spec.fs, &theta);
  double y = 0.0, r = 0.0;
  int k = 0;
  for (auto _ : state) {
    r = (k++ & 1023) * 1e-3;
    y = law.step(r, 0.1 * y);
    benchmark::DoNotOptimize(y);
  }
}
BENCHMARK(BM_MrcLawStep);

static void BM_SylvesterMap(benchmark::State& state) {
  nc::SylvesterMapper mapper(nc::DesignSpec::paper());
  nc::ThetaC theta;
  nc::PlantParameters p = nc::table1::kWithPayload;
  int k = 0;
  for (auto _ : state) {
    p.b0 = 1.97e6 * (1.0 + 1e-6 * (k++ & 255));  // a new estimate each call
    const nc::MapStatus st = mapper.map(p, theta);
    benchmark::DoNotOptimize(st);
    benchmark::DoNotOptimize(theta);
  }
}
BENCHMARK(BM_SylvesterMap);

static void BM_SylvesterMapWithDiagnostics(benchmark::State& state) {
  nc::SylvesterMapper mapper(nc::DesignSpec::paper());
  nc::ThetaC theta;
  nc::MapInfo info;
  for (auto _ : state) {
    const nc::MapStatus st = mapper.map(nc::table1::kWithPayload, theta, &info);
    benchmark::DoNotOptimize(st);
    benchmark::DoNotOptimize(info);
  }
}
BENCHMARK(BM_SylvesterMapWithDiagnostics);
