// The loop's RT path (LoopRunner::tick with the in-process twin): no heap allocation per
// sample, theta_c swapped at its valid_from, samples handed over through the SPSC ring.
#include <unistd.h>

#include <gtest/gtest.h>

#include "config/service_config.hpp"
#include "loop.hpp"
#include "sim/experiment.hpp"
#include "support/alloc_counter.hpp"

namespace nc = nanomrac::control;

TEST(LoopRt, TickAllocatesNothingAndAppliesThetaAtValidFrom) {
  nanomrac::config::ServiceConfig cfg;
  cfg.loop.daq = nanomrac::config::LoopSettings::Daq::kTwin;
  cfg.loop.clock = nanomrac::config::LoopSettings::Clock::kFreerun;
  nanomrac::dds::Participant part(120 + static_cast<int>(::getpid() % 20), "test-loop-rt");
  nanomrac::loop::LoopRunner runner(cfg, part);
  nanomrac::loop::TwinDaq daq(nanomrac::sim::twin_params(cfg.sim));
  ASSERT_EQ(daq.start(), nanomrac::loop::DaqResult::kOk);
  for (std::uint64_t k = 0; k < 100; ++k) ASSERT_TRUE(runner.tick(daq, k));

  nc::SylvesterMapper mapper(cfg.sim.estimator.spec);
  nc::ThetaC t;
  ASSERT_EQ(mapper.map(nc::table1::kWithPayload, t), nc::MapStatus::kOk);
  nanomrac::loop::PendingTheta p;
  p.seq = 1;
  p.valid_from = 5000;
  p.ok = true;
  p.theta = nc::to_scaled(t, mapper.omega_n());
  ASSERT_TRUE(runner.offer_theta(p));

  std::size_t allocs = 0;
  std::uint64_t applied_at = 0;
  {
    nanomrac::testing::ScopedAllocCount count;
    for (std::uint64_t k = 100; k < 10100; ++k) {
      ASSERT_TRUE(runner.tick(daq, k));
      if (applied_at == 0 && runner.theta_sequence() == 1) applied_at = k;
    }
    allocs = count.count();
  }
  EXPECT_EQ(allocs, 0u) << "heap allocations on the RT path";
  EXPECT_EQ(applied_at, 5000u);  // freerun: at the first tick at or after valid_from
  nanomrac::loop::Sample s{};
  std::uint64_t n = 0, last = 0;
  while (runner.pop_sample(s)) {
    last = s.k;
    ++n;
  }
  EXPECT_EQ(n, 10100u);
  EXPECT_EQ(last, 10099u);
}
