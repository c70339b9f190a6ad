// Adaptive-loop benchmarks: estimator step (regressor filters + adaptive law, and with
// the mapping every N samples), twin step, the closed-loop core's tick, and the whole
// offline experiment.
// Run: build/bin/bench_adaptive --benchmark_repetitions=5 --benchmark_report_aggregates_only=true
#include <cmath>
#include <memory>
#include <vector>

#include <benchmark/benchmark.h>

#include "estimation/estimator.hpp"
#include "sim/experiment.hpp"
#include "loop/run_core.hpp"
#include "sim/scan.hpp"
#include "twin/twin.hpp"

namespace ne = nanomrac::estimation;
namespace nc = nanomrac::control;

static void BM_EstimatorStep(benchmark::State& state) {
  ne::EstimatorConfig cfg;
  cfg.map_every = static_cast<int>(state.range(0));
  cfg.law.kind = static_cast<ne::LawKind>(state.range(1));
  ne::Estimator est(cfg, nc::table1::kWithoutPayload);
  int k = 0;
  for (auto _ : state) {
    const double t = (k++ & 4095) * 2.5e-5;
    auto r = est.step(2.0 * std::sin(314.0 * t), 0.3 * std::sin(314.0 * t - 0.1));
    benchmark::DoNotOptimize(r);
  }
  state.SetLabel(std::string(ne::to_string(cfg.law.kind)) + ", map every " + std::to_string(cfg.map_every));
}
// Almost without mapping (the longest N the estimator takes), with the default N = 40, and the
// paper's every-sample mapping.
BENCHMARK(BM_EstimatorStep)->Args({ne::kMaxMapEvery, 0})->Args({40, 0})->Args({1, 0})->Args({40, 1})->Args({40, 2});

static void BM_TwinStep(benchmark::State& state) {
  nanomrac::twin::TwinParams p;
  if (state.range(0) == 0) p.mode = nanomrac::twin::TwinParams::Mode::kIdeal;
  nanomrac::twin::DigitalTwin twin(p);
  int k = 0;
  for (auto _ : state) {
    const double y = twin.read_adc();
    twin.write_dac(20.0 * std::sin((k++ & 4095) * 0.01));
    benchmark::DoNotOptimize(y);
  }
  state.SetLabel(state.range(0) == 0 ? "ideal" : "twin");
}
BENCHMARK(BM_TwinStep)->Arg(0)->Arg(1);

// The closed-loop core's sample (law + Wm + theta_c queue check), what the loop's RT
// thread and sim::run both run.
static void BM_ClosedLoopTick(benchmark::State& state) {
  nanomrac::loop::CoreConfig c;
  c.run = nanomrac::loop::preset("stationary-1");
  nanomrac::loop::ClosedLoop core(c, nc::table1::kWithoutPayload);
  nanomrac::loop::LoopSample s;
  std::uint64_t k = 0;
  for (auto _ : state) {
    benchmark::DoNotOptimize(core.tick(k, 1e-3 * static_cast<double>(k & 1023), s));
    ++k;
  }
}
BENCHMARK(BM_ClosedLoopTick);

static void BM_Experiment10s(benchmark::State& state) {
  nanomrac::sim::SimConfig c;
  c.experiment = nanomrac::loop::preset("payload-step");
  if (state.range(0) == 0) c.twin.mode = nanomrac::twin::TwinParams::Mode::kIdeal;
  c.record_every = 1 << 30;
  for (auto _ : state) {
    auto r = nanomrac::sim::run(c);
    benchmark::DoNotOptimize(r);
  }
  state.SetLabel(state.range(0) == 0 ? "ideal plant" : "twin");
}
BENCHMARK(BM_Experiment10s)->Arg(0)->Arg(1)->Unit(benchmark::kMillisecond)->Iterations(3);

// Samples per second of the offline drivers with 1, 2 and 3 axes, the same per-sample rules
// (sim/axis_run.hpp) for each axis: one axis is sim::run's payload-less stationary run; two is
// sim::scan's raster on the two-axis twin; three adds a z axis holding its position. The
// issue's bound is the 3-axis tick within 3x the 1-axis one: compare the per-sample times.
static void BM_SamplesPerAxes(benchmark::State& state) {
  const int axes = static_cast<int>(state.range(0));
  nanomrac::scan::RasterSpec r;
  r.lines = 16;
  r.pixels = 128;
  r.turnaround = 0.1;
  std::uint64_t samples = 0;
  if (axes == 1) {
    nanomrac::sim::SimConfig c;
    c.experiment = nanomrac::loop::preset("stationary-1");
    c.experiment.duration_s = 16 * 800 / 40000.0;
    c.record_every = 1000;
    for (auto _ : state) samples += nanomrac::sim::run(c).samples;
  } else {
    nanomrac::sim::SimConfig x;
    x.stage.axes = axes;  // the configuration's stage.axes: z the stage section's third axis
    const nanomrac::sim::ScanConfig c = nanomrac::sim::stage_scan(x, r);
    for (auto _ : state) samples += nanomrac::sim::scan(c).samples;
  }
  state.counters["ns_per_sample"] =
      benchmark::Counter(static_cast<double>(samples), benchmark::Counter::kIsRate | benchmark::Counter::kInvert);
  state.SetLabel(std::to_string(axes) + (axes == 1 ? " axis (sim::run)" : " axes (sim::scan)"));
}
BENCHMARK(BM_SamplesPerAxes)->Arg(1)->Arg(2)->Arg(3)->Unit(benchmark::kMillisecond)->Iterations(5);

// The loop's own tick for 1, 2 and 3 axes, what mrac-loop's RT thread computes per sample: each
// axis's run core (ADC read, reference from the trajectory, reference model, MRC law, DAC
// write, guard) on a converter card whose ADC channels replay what the stage measured in a
// closed-loop scan of the same trajectory (sim::scan, recorded first): no plant simulated, no
// estimator (the estimator service's), the law fed real measurements. Axes 0 and 1 run a
// 50 Hz raster, axis 2 (a copy of axis x) holds. Every core has axis x's design (the cost of a
// tick does not depend on its numbers; open loop, as here, the y design's controller is itself
// unstable and overflows within 2 s). Compare the per-tick times.
namespace {
struct CardChannel {  // a card's channel as the core's DAQ: register reads and writes
  const std::vector<double>* adc = nullptr;
  std::uint64_t k = 0;
  double u = 0.0;
  nanomrac::loop::DaqResult read(double& v) noexcept {
    v = (*adc)[k];
    return nanomrac::loop::DaqResult::kOk;
  }
  nanomrac::loop::DaqResult write(double w) noexcept {
    u = w;
    ++k;
    return nanomrac::loop::DaqResult::kOk;
  }
  [[nodiscard]] double held() const noexcept { return u; }
  [[nodiscard]] bool saturated() const noexcept { return false; }
};
constexpr std::uint64_t kTicks = 200000;  // 5 s at 40 kHz, per repetition
nanomrac::sim::ScanConfig three_axis_raster() {
  nanomrac::scan::RasterSpec r;
  r.lines = 256;
  r.turnaround = 0.1;
  nanomrac::sim::SimConfig x;
  x.stage.axes = 3;  // the configuration's stage.axes
  return nanomrac::sim::stage_scan(x, r);
}
}  // namespace

static void BM_LoopTickPerAxes(benchmark::State& state) {
  const int axes = static_cast<int>(state.range(0));
  const nanomrac::sim::ScanConfig c = three_axis_raster();
  static const std::vector<std::vector<double>> adc = [&] {  // each axis's measured y, once
    std::vector<std::vector<double>> y(3);
    nanomrac::sim::scan(c, {}, [&](std::uint64_t, const nanomrac::loop::LoopSample* s) {
      for (int a = 0; a < 3; ++a) y[a].push_back(s[a].y);
    });
    return y;
  }();
  if (adc[0].size() < kTicks) {
    state.SkipWithError("the recorded scan is shorter than the ticks");
    return;
  }
  const nanomrac::scan::Trajectory traj(c.trajectory);
  std::vector<std::unique_ptr<nanomrac::loop::RunCore>> cores;
  std::vector<CardChannel> ch(3);
  nanomrac::loop::LoopSample s[3];
  for (int a = 0; a < axes; ++a) {
    nanomrac::loop::CoreConfig cc = nanomrac::sim::core_config(c.axes[0]);
    cc.trajectory = &traj;
    cc.axis = a;
    cores.push_back(std::make_unique<nanomrac::loop::RunCore>(cc, nanomrac::loop::initial_estimate(c.axes[0].experiment),
                                                              c.axes[0].guard, 40000.0, /*timed=*/false));
    ch[a].adc = &adc[a];
  }
  std::uint64_t k = 0;
  for (auto _ : state) {
    for (int a = 0; a < axes; ++a)
      if (const auto st = cores[a]->tick(ch[a], k, s[a]); st != nanomrac::loop::RunCore::Step::kOk && st != nanomrac::loop::RunCore::Step::kGuard) {
        state.SkipWithError(("axis " + std::to_string(a) + ": " + cores[a]->describe(st, k)).c_str());
        break;
      }
    ++k;
  }
  benchmark::DoNotOptimize(s);
  state.SetLabel(std::to_string(axes) + (axes == 1 ? " axis" : " axes"));
}
BENCHMARK(BM_LoopTickPerAxes)->Arg(1)->Arg(2)->Arg(3)->Iterations(kTicks);

// The frame offline: 256 x 256 at 50 Hz over 6 um on the two-axis twin (sim::scan:
// both axes' loops, estimators, the twin, the images and their figures). The counter is its
// wall time over its scan time (the bound: below 1/20 = 0.05).
static void BM_TwoAxisFrame(benchmark::State& state) {
  nanomrac::scan::RasterSpec r;
  r.lines = 256;
  r.pixels = 256;
  r.turnaround = 0.1;
  const nanomrac::sim::ScanConfig c = nanomrac::sim::stage_scan(nanomrac::sim::SimConfig{}, r);
  double scan_s = 0.0;
  for (auto _ : state) {
    const auto res = nanomrac::sim::scan(c);
    scan_s += static_cast<double>(res.samples) / c.trajectory.fs;
  }
  state.counters["wall_over_scan_time"] =
      benchmark::Counter(scan_s, benchmark::Counter::kIsRate | benchmark::Counter::kInvert);
  state.SetLabel("256 x 256 at 50 Hz, 2 axes");
}
BENCHMARK(BM_TwoAxisFrame)->Unit(benchmark::kMillisecond)->Iterations(3);
