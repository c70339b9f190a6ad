// The loop service's RT path (RunEngine::tick: DAQ read, the core's tick, DAQ write, the
// handoff to the SPSC ring) with the in-process twin: no heap allocation per sample,
// theta_c swapped at its valid_from, every sample handed over in order.
#include <atomic>
#include <memory>
#include <vector>

#include <gtest/gtest.h>

#include "config/service_config.hpp"
#include "run_engine.hpp"
#include "sim/experiment.hpp"
#include "support/alloc_counter.hpp"

namespace nc = nanomrac::control;
namespace nl = nanomrac::loop;

TEST(LoopRt, TickAllocatesNothingAndAppliesThetaAtValidFrom) {
  nl::RunPlan plan;
  plan.run_id = 1;
  plan.cfg.loop.daq = nanomrac::config::LoopSettings::Daq::kTwin;
  plan.clock = nanomrac::config::LoopSettings::Clock::kFreerun;
  plan.spec = nl::preset("stationary-1");
  nl::TwinDaq daq;
  auto ring = std::make_unique<nl::RunEngine::Ring>();
  nl::RunEngine engine(plan, daq, *ring, nullptr, nullptr);
  std::atomic<bool> cancel{false};
  ASSERT_EQ(daq.start(1, nanomrac::sim::twin_params(nanomrac::config::to_sim(plan.cfg, plan.spec)), cancel),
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
