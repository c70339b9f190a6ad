#include <atomic>
#include <cstdint>
#include <thread>
#include <vector>

#include <gtest/gtest.h>
#include <pthread.h>
#include <sched.h>
#include <sys/prctl.h>

#include "rt/rt_bootstrap.hpp"
#include "rt/spsc_ring.hpp"
#include "rt/triple_buffer.hpp"
#include "support/alloc_counter.hpp"

namespace nr = nanomrac::rt;

TEST(SpscRing, FifoOrderFullAndEmpty) {
  nr::SpscRing<int, 4> ring;
  int v = 0;
  EXPECT_FALSE(ring.pop(v));
  for (int i = 0; i < 4; ++i) EXPECT_TRUE(ring.push(i));
  EXPECT_FALSE(ring.push(99));  // full: refused, not overwritten
  for (int i = 0; i < 4; ++i) {
    ASSERT_TRUE(ring.pop(v));
    EXPECT_EQ(v, i);
  }
  EXPECT_FALSE(ring.pop(v));
}

TEST(SpscRing, TwoThreadsLoseNothing) {
  struct Sample {
    std::uint64_t k;
    double y;
  };
  auto ring = std::make_unique<nr::SpscRing<Sample, 1024>>();
  constexpr std::uint64_t kN = 2'000'000;
  std::thread producer([&] {
    for (std::uint64_t k = 0; k < kN;) {
      if (ring->push({k, 0.5 * static_cast<double>(k)})) ++k;
    }
  });
  std::uint64_t expect = 0;
  bool ordered = true;
  Sample s{};
  while (expect < kN) {
    if (!ring->pop(s)) continue;
    ordered = ordered && s.k == expect && s.y == 0.5 * static_cast<double>(expect);
    ++expect;
  }
  producer.join();
  EXPECT_TRUE(ordered);
}

TEST(TripleBuffer, ReaderSeesWholeNewestValues) {
  struct Theta {
    std::uint64_t seq;
    double v[32];
  };
  nr::TripleBuffer<Theta> tb(Theta{0, {}});
  std::atomic<bool> done{false};
  std::thread writer([&] {
    for (std::uint64_t s = 1; s <= 200000; ++s) {
      Theta& t = tb.back();
      t.seq = s;
      for (double& x : t.v) x = static_cast<double>(s);
      tb.publish();
    }
    done = true;
  });
  std::uint64_t last = 0;
  bool torn = false, backwards = false;
  while (!done || tb.update()) {
    tb.update();
    const Theta& t = tb.front();
    for (double x : t.v) torn = torn || x != static_cast<double>(t.seq);
    backwards = backwards || t.seq < last;
    last = t.seq;
  }
  writer.join();
  tb.update();
  EXPECT_FALSE(torn);
  EXPECT_FALSE(backwards);
  EXPECT_EQ(tb.front().seq, 200000u);  // the newest value is never lost
}

TEST(TripleBuffer, UpdateWithoutNewValueKeepsFront) {
  nr::TripleBuffer<int> tb(7);
  EXPECT_FALSE(tb.update());
  EXPECT_EQ(tb.front(), 7);
  tb.write(8);
  tb.write(9);  // replaces the untaken 8
  EXPECT_TRUE(tb.update());
  EXPECT_EQ(tb.front(), 9);
  EXPECT_FALSE(tb.update());
  EXPECT_EQ(tb.front(), 9);
}

TEST(RtPrimitives, AllocateNothing) {
  nr::SpscRing<double, 64> ring;
  nr::TripleBuffer<double> tb;
  nanomrac::testing::ScopedAllocCount count;
  double v = 0.0;
  for (int i = 0; i < 10000; ++i) {
    (void)ring.push(i);
    (void)ring.pop(v);
    tb.write(i);
    (void)tb.update();
  }
  EXPECT_EQ(count.count(), 0u);
}

TEST(PeriodicClock, KeepsAbsoluteDeadlinesAndCountsOverruns) {
  nr::PeriodicClock clock(1'000'000);  // 1 ms
  const std::int64_t t0 = nr::PeriodicClock::now_ns();
  clock.start();
  std::int64_t late = 0;
  for (int i = 0; i < 20; ++i) late = clock.wait();
  const std::int64_t elapsed = nr::PeriodicClock::now_ns() - t0;
  EXPECT_GE(elapsed, 19'000'000);  // absolute deadlines: no drift below the period sum
  // And none above it: the last wait ended at its deadline, start + (20 + skipped) periods,
  // plus the lateness it reported — whatever the machine's load made of the other 19 (a
  // clock that slept relative periods would add each one's lateness). The 0.5 ms are the
  // instructions around start() and after the last wait, not the load (19 relative sleeps
  // would add at least 19 x 50 us of timer slack).
  EXPECT_LT(elapsed - late, (20 + static_cast<std::int64_t>(clock.overruns())) * 1'000'000 + 500'000)
      << "elapsed " << elapsed << " ns, last lateness " << late << " ns, " << clock.overruns() << " periods skipped";
  // Stall for 5.5 periods: the next wait reports the lateness and skips the missed ticks.
  const std::int64_t stall_end = nr::PeriodicClock::now_ns() + 5'500'000;
  while (nr::PeriodicClock::now_ns() < stall_end) {
  }
  const std::uint64_t before = clock.overruns();
  late = clock.wait();
  EXPECT_GT(late, 4'000'000);
  EXPECT_GE(clock.overruns() - before, 4u);
  EXPECT_THROW(nr::PeriodicClock(0), std::invalid_argument);
}

TEST(RtBootstrap, ReportsWhatWasGranted) {
  std::thread t([] {
    nr::RtOptions o;
    o.lock_memory = false;  // keep the test process unlocked
    o.priority = 10;
    o.cpu = 0;
    const nr::RtReport r = nr::apply(o);
    // Root in CI gets SCHED_FIFO; elsewhere the refusal is a warning, not a failure.
    int policy = 0;
    sched_param sp{};
    ASSERT_EQ(pthread_getschedparam(pthread_self(), &policy, &sp), 0);
    if (r.fifo) {
      EXPECT_EQ(policy, SCHED_FIFO);
      EXPECT_EQ(sp.sched_priority, 10);
    } else {
      EXPECT_NE(policy, SCHED_FIFO);
      EXPECT_FALSE(r.warnings.empty());
    }
    EXPECT_TRUE(r.slack_set);
    EXPECT_LE(prctl(PR_GET_TIMERSLACK, 0, 0, 0, 0), 1);  // the kernel reports 0 for RT threads
  });
  t.join();
}
