// The loop service's RT path (RunEngine::tick: DAQ read, the core's tick, DAQ write, the
// handoff to the SPSC ring) with the in-process twin: no heap allocation per sample,
// theta_c swapped at its valid_from, every sample handed over in order.
#include <atomic>
#include <chrono>
#include <cstdio>
#include <memory>
#include <vector>

#include <gtest/gtest.h>

#include "config/service_config.hpp"
#include "run_engine.hpp"
#include "sim/experiment.hpp"
#include "support/alloc_counter.hpp"

namespace nc = nanomrac::control;
namespace nl = nanomrac::loop;

namespace {
/// Run 1 of stationary-1 on the loop's in-process twin, freerun (no DDS, no pacing).
nl::RunPlan twin_freerun_plan() {
  nl::RunPlan plan;
  plan.run_id = 1;
  plan.cfg.loop.daq = nanomrac::config::LoopSettings::Daq::kTwin;
  plan.clock = nanomrac::config::LoopSettings::Clock::kFreerun;
  plan.spec = nl::preset("stationary-1");
  return plan;
}
}  // namespace

TEST(LoopRt, TickAllocatesNothingAndAppliesThetaAtValidFrom) {
  nl::RunPlan plan = twin_freerun_plan();
  nl::TwinDaq daq;
  auto ring = std::make_unique<nl::RunEngine::Ring>();
  nl::RunEngine engine(plan, daq, *ring, nullptr, nullptr);
  std::atomic<bool> cancel{false};
  ASSERT_EQ(daq.start(1, nanomrac::sim::twin_params(nanomrac::sim::from_config(plan.cfg, plan.spec)), cancel),
            nl::DaqResult::kOk);
  for (std::uint64_t k = 0; k < 100; ++k) ASSERT_EQ(engine.tick(daq, k), nl::RunEngine::Step::kOk);

  nc::SylvesterMapper mapper(plan.cfg.estimator.spec);
  nc::ThetaC t;
  ASSERT_EQ(mapper.map(nc::table1::kWithPayload, t), nc::MapStatus::kOk);
  ASSERT_TRUE(engine.offer_theta({1, 5000, 0, nc::to_scaled(t, mapper.omega_n())}));

  std::size_t allocs = 0;
  std::uint64_t applied_at = 0;
  {
    nanomrac::testing::ScopedAllocCount count;
    for (std::uint64_t k = 100; k < 10100; ++k) {
      ASSERT_EQ(engine.tick(daq, k), nl::RunEngine::Step::kOk);
      if (applied_at == 0 && engine.theta_sequence() == 1) applied_at = k;
    }
    allocs = count.count();
  }
  EXPECT_EQ(allocs, 0u) << "heap allocations on the RT path";
  EXPECT_EQ(applied_at, 5000u);  // freerun: at the first tick at or after valid_from
  nl::LoopSample s{};
  std::uint64_t n = 0, last = 0;
  bool in_order = true;
  while (engine.pop_sample(s)) {
    in_order = in_order && s.k == n;
    last = s.k;
    ++n;
  }
  EXPECT_EQ(n, 10100u);
  EXPECT_EQ(last, 10099u);
  EXPECT_TRUE(in_order);
}

// A raster run's tick (both axes on the stage's twin, each its core on the trajectory): no
// heap allocation per sample, both axes' samples handed over in order, axis by axis, the
// height on axis x's.
TEST(LoopRt, ARasterTickOfBothAxesAllocatesNothing) {
  nl::RunPlan plan = twin_freerun_plan();
  plan.spec.reference = nl::ReferenceKind::kRaster;
  plan.spec.lines = 8;
  plan.spec.pixels = 64;
  nl::TwinDaq unused;
  auto ring = std::make_unique<nl::RunEngine::Ring>();
  nl::RunEngine engine(plan, unused, *ring, nullptr, nullptr);
  ASSERT_EQ(engine.axes(), 2);
  for (std::uint64_t k = 0; k < 100; ++k) ASSERT_EQ(engine.tick(unused, k), nl::RunEngine::Step::kOk);
  std::size_t allocs = 0;
  {
    nanomrac::testing::ScopedAllocCount count;
    for (std::uint64_t k = 100; k < 6100; ++k) ASSERT_EQ(engine.tick(unused, k), nl::RunEngine::Step::kOk);
    allocs = count.count();
  }
  EXPECT_EQ(allocs, 0u) << "heap allocations on the RT path of a raster";
  nl::LoopSample s{};
  std::uint64_t n = 0;
  bool in_order = true, heights = false;
  while (engine.pop_sample(s)) {
    in_order = in_order && s.k == n / 2 && s.axis == n % 2;
    heights = heights || (s.axis == 0 && s.height != 0.0);
    ++n;
  }
  EXPECT_EQ(n, 2u * 6100u);
  EXPECT_TRUE(in_order);
  EXPECT_TRUE(heights) << "the height channel on axis x's samples";
}

TEST(LoopRt, TheInProcessTwinTakesAPayloadCommandAtItsSampleWithoutAllocating) {
  std::atomic<bool> cancel{false};
  nanomrac::twin::TwinParams tp;
  tp.mode = nanomrac::twin::TwinParams::Mode::kIdeal;
  auto response = [&](bool command) {
    nl::TwinDaq daq;
    EXPECT_EQ(daq.start(1, tp, cancel), nl::DaqResult::kOk);
    if (command) {
      EXPECT_TRUE(daq.set_payload(true, 100));
    }
    std::vector<double> y(400);
    nanomrac::testing::ScopedAllocCount count;
    for (auto& v : y) {
      EXPECT_EQ(daq.read(v), nl::DaqResult::kOk);
      EXPECT_EQ(daq.write(1.0), nl::DaqResult::kOk);
    }
    EXPECT_EQ(count.count(), 0u);
    return y;
  };
  const auto a = response(false), b = response(true);
  for (int k = 0; k <= 100; ++k) EXPECT_EQ(a[k], b[k]) << k;  // the same up to the command's sample
  EXPECT_NE(a[399], b[399]);                                   // the payload changed the stage after it
}

// One run driver: the loop service's engine (its RT thread over the in-process twin) and
// the offline run (sim::run) of one configuration are the same driver, so a loop that
// loses the stage ends at the same sample, with the same reason and the same tracking
// figures, in both (docs/services.md, "One run driver, one divergence policy").
TEST(OneDriver, AGuardTripOfflineIsTheLoopServicesTripAtTheSameSampleWithTheSameReason) {
  nl::RunPlan plan = twin_freerun_plan();
  plan.spec.duration_s = 2;
  plan.spec.adapt = false;
  plan.spec.initial_estimate_scale = 0.2;  // a controller for a stage 5x less sensitive: unstable
  nl::TwinDaq daq;
  auto ring = std::make_unique<nl::RunEngine::Ring>();
  nl::RunEngine engine(plan, daq, *ring, nullptr, nullptr);
  engine.start();
  const nl::RunOutcome o = engine.finish();
  ASSERT_EQ(o.end, nanomrac::msg::RUN_END_FAULT) << o.reason;
  ASSERT_NE(o.reason.find("guard:"), std::string::npos) << o.reason;

  const nanomrac::sim::SimResult r = nanomrac::sim::run(nanomrac::sim::from_config(plan.cfg, plan.spec));
  ASSERT_TRUE(r.diverged);
  EXPECT_EQ(r.diverged_what, "loop: " + o.reason);
  EXPECT_EQ(r.samples, o.samples);
  EXPECT_LT(r.samples, 80000u) << "the offline run went on past the trip";
  EXPECT_EQ(r.tracking.rmse_um, o.tracking.rmse_um);
  EXPECT_EQ(r.tracking.max_err_um, o.tracking.max_err_um);
  std::printf("both: %s after %llu samples\n", o.reason.c_str(), static_cast<unsigned long long>(o.samples));
}

// The estimator's divergence offline follows the services' policy: the estimate out of
// bounds is not applied, the estimator restarts and the run goes on to its end on the last
// good theta_c; the experiment is reported diverged from the first restart.
TEST(OneDriver, ADivergingEstimatorOfflineRestartsAndTheRunGoesOnAsInTheServices) {
  nanomrac::config::ServiceConfig cfg;
  nl::RunSpec spec = nl::preset("stationary-1");
  spec.duration_s = 1.5;
  nanomrac::sim::SimConfig c = nanomrac::sim::from_config(cfg, spec);
  c.estimator.law.gamma = {5e9, 5e4, 5e10};  // 1000x the paper's: BS3 at 40 kHz is unstable
  const nanomrac::sim::SimResult r = nanomrac::sim::run(c);
  ASSERT_TRUE(r.diverged);
  EXPECT_EQ(r.diverged_what.rfind("estimator: estimate [", 0), 0u) << r.diverged_what;
  EXPECT_NE(r.diverged_what.find("re-initialised from the run's initial estimate"), std::string::npos);
  EXPECT_LT(r.diverged_at_s, 0.1);
  EXPECT_EQ(r.samples, 60000u) << "the run ends at its end, not at the estimator's divergence";
  EXPECT_LT(r.tracking.max_err_um, 2.0) << "the loop kept the stage (no guard trip, bounded error)";
  std::printf("%s at %.4f s; %llu theta_c applied, last second max |e| %.3g um\n", r.diverged_what.c_str(),
              r.diverged_at_s, static_cast<unsigned long long>(r.theta_c_updates), r.tracking.max_err_um);
}

// A key added through the field table (loop.max_theta_jump) reaches the loop's theta_c
// gate from the YAML, offline as in the loop service: a bound no estimate can meet refuses
// every theta_c as a jump; out of range, the YAML is refused naming the key.
TEST(OneDriver, TheThetaJumpBoundFromTheYamlIsTheGatesOfflineAsInTheLoop) {
  auto run_with = [](const std::string& yaml) {
    const nanomrac::config::ServiceConfig cfg = nanomrac::config::parse_service_config(yaml, "test");
    nanomrac::config::validate(cfg);  // what every loader of a configuration does
    nl::RunSpec spec = nl::preset("stationary-1");
    spec.duration_s = 0.5;
    return nanomrac::sim::run(nanomrac::sim::from_config(cfg, spec));
  };
  const auto dflt = run_with("loop: {}\n");
  EXPECT_EQ(dflt.refusals, 0u) << dflt.last_refusal;
  EXPECT_GT(dflt.theta_c_updates, 400u);
  const auto tight = run_with("loop: {max_theta_jump: 1e-12}\n");
  EXPECT_GT(tight.refusals, 400u);
  EXPECT_EQ(tight.theta_c_updates, 0u);
  EXPECT_NE(tight.last_refusal.find("absurd jump"), std::string::npos) << tight.last_refusal;
  try {
    (void)run_with("loop: {max_theta_jump: 20}\n");
    FAIL() << "max_theta_jump = 20 accepted";
  } catch (const std::invalid_argument& e) {
    EXPECT_NE(std::string(e.what()).find("loop.max_theta_jump = 20 is out of range (0, 10]"), std::string::npos)
        << e.what();
  }
}

namespace {
// A DAQ that cannot keep the period: the twin behind a conversion that takes 60 us (more than
// two 25 us periods at 40 kHz), as a DAQ over a network would.
class SlowDaq final : public nl::Daq {
 public:
  nl::DaqResult start(std::uint64_t run_id, const nanomrac::twin::TwinParams& p, const std::atomic<bool>& cancel) override {
    return twin_.start(run_id, p, cancel);
  }
  nl::DaqResult read(double& y) noexcept override {
    const auto until = std::chrono::steady_clock::now() + std::chrono::microseconds(60);
    while (std::chrono::steady_clock::now() < until) {
    }
    return twin_.read(y);
  }
  nl::DaqResult write(double u) noexcept override { return twin_.write(u); }
  [[nodiscard]] double held() const noexcept override { return twin_.held(); }
  void safe(double u) noexcept override { twin_.safe(u); }

 private:
  nl::TwinDaq twin_;
};

// A realtime run on it (the RT thread at normal priority: a test shares the machine).
nl::RunOutcome realtime_on_slow_daq(double max_missed_fraction) {
  nl::RunPlan plan = twin_freerun_plan();
  plan.clock = nanomrac::config::LoopSettings::Clock::kRealtime;
  plan.spec.duration_s = 0.5;
  plan.cfg.loop.rt.priority = 0;
  plan.cfg.loop.rt.lock_memory = false;
  plan.cfg.loop.rt.max_missed_fraction = max_missed_fraction;
  SlowDaq daq;
  auto ring = std::make_unique<nl::RunEngine::Ring>();
  nl::RunEngine engine(plan, daq, *ring, nullptr, nullptr);
  engine.start();
  return engine.finish();
}
}  // namespace

// A realtime loop whose DAQ cannot answer within a period does not end "completed" with
// millions of overruns: past loop.rt.max_missed_fraction of the last second's periods it
// faults, saying the fraction, the bound and the period; with the bound at 1 (never) the
// same run completes and its overruns say what it missed.
TEST(LoopRt, ARealtimeLoopThatMissesItsPeriodsFaultsWithTheReason) {
  const auto o = realtime_on_slow_daq(0.3);
  EXPECT_EQ(o.end, nanomrac::msg::RUN_END_FAULT) << o.reason;
  EXPECT_EQ(o.fault, nanomrac::msg::FAULT_MISSED_PERIODS) << o.reason;
  EXPECT_NE(o.reason.find("missed periods: the realtime loop missed"), std::string::npos) << o.reason;
  EXPECT_NE(o.reason.find("loop.rt.max_missed_fraction = 0.3"), std::string::npos) << o.reason;
  EXPECT_NE(o.reason.find("the period of 25 us"), std::string::npos) << o.reason;
  EXPECT_LT(o.samples, 20000u) << "it ran to its end";
  EXPECT_GT(o.overruns, o.samples / 2) << "each 60 us read spans more than two periods";
  const auto never = realtime_on_slow_daq(1.0);
  EXPECT_EQ(never.end, nanomrac::msg::RUN_END_COMPLETED) << never.reason;
  EXPECT_EQ(never.samples, 20000u);
  EXPECT_GT(never.overruns, never.samples) << "it missed more periods than it ran";
}
