// The closed-loop core: theta_c at valid_from or on arrival, no allocation on the RT path,
// the theta_c gate's verdicts, tracking metrics against closed forms, run specs.
#include <cmath>
#include <limits>
#include <memory>
#include <vector>

#include <gtest/gtest.h>

#include "control/plant_model.hpp"
#include "loop/closed_loop.hpp"
#include "loop/run_spec.hpp"
#include "loop/theta_gate.hpp"
#include "loop/tracking.hpp"
#include "support/alloc_counter.hpp"

namespace nl = nanomrac::loop;
namespace nc = nanomrac::control;

namespace {
nl::ThetaUpdate update_for(const nc::PlantParameters& p, std::uint64_t seq, std::uint64_t valid_from) {
  nc::SylvesterMapper m(nc::DesignSpec::paper());
  nc::ThetaC t;
  EXPECT_EQ(m.map(p, t), nc::MapStatus::kOk);
  return {seq, valid_from, 0, nc::to_scaled(t, m.omega_n())};
}
}  // namespace

// An identification run's core (ident/excitation.hpp): open loop the DAC's u is the excitation
// itself and y_m = y (the guard's tracking bound never trips), closed loop the excitation is
// the reference; both without allocating, the last sample held after the excitation's end.
TEST(ClosedLoop, AnExcitationPlaysOpenOrClosedLoopWithoutAllocating) {
  const auto x = std::make_shared<const std::vector<double>>(std::vector<double>{0.5, -0.25, 1.0, 0.125});
  for (const bool open : {true, false}) {
    nl::CoreConfig c;
    c.run = nl::preset("stationary-1");
    c.run.reference = nl::ReferenceKind::kExcitation;
    c.excitation = x;
    c.open_loop = open;
    nl::ClosedLoop core(c, nc::table1::kWithoutPayload);
    nl::LoopSample s;
    std::size_t allocs = 0;
    std::vector<double> r(6), u(6), ym(6);
    {
      nanomrac::testing::ScopedAllocCount count;
      for (std::uint64_t k = 0; k < 6; ++k) {
        if (core.tick(k, 0.01 * static_cast<double>(k), s) != nl::TickResult::kOk) break;
        r[k] = s.r, u[k] = s.u, ym[k] = s.ym;
      }
      allocs = count.count();
    }
    EXPECT_EQ(allocs, 0u) << "heap allocations in ClosedLoop::tick (open loop " << open << ")";
    for (std::uint64_t k = 0; k < 6; ++k) EXPECT_EQ(r[k], (*x)[std::min<std::size_t>(k, 3)]) << k;
    if (open) {
      for (std::uint64_t k = 0; k < 6; ++k) {
        EXPECT_EQ(u[k], r[k]) << "open loop: u is the excitation";
        EXPECT_EQ(ym[k], 0.01 * static_cast<double>(k)) << "open loop: y_m = y";
      }
    } else {
      EXPECT_NE(u[1], r[1]) << "closed loop: u is the law's";
    }
  }
  nl::CoreConfig bad;
  bad.run = nl::preset("stationary-1");
  bad.open_loop = true;
  EXPECT_THROW(nl::ClosedLoop(bad, nc::table1::kWithoutPayload), std::invalid_argument);
}

TEST(ClosedLoop, AppliesThetaAtValidFromWithoutAllocating) {
  nl::CoreConfig c;
  c.run = nl::preset("stationary-1");
  nl::ClosedLoop core(c, nc::table1::kWithoutPayload);
  nl::LoopSample s;
  for (std::uint64_t k = 0; k < 100; ++k) ASSERT_EQ(core.tick(k, 0.0, s), nl::TickResult::kOk);
  ASSERT_TRUE(core.offer(update_for(nc::table1::kWithPayload, 1, 5000)));
  ASSERT_TRUE(core.offer(update_for(nc::table1::kWithoutPayload, 2, 5001)));
  std::uint64_t applied_at = 0, flagged = 0;
  std::size_t allocs = 0;
  {
    nanomrac::testing::ScopedAllocCount count;
    for (std::uint64_t k = 100; k < 10000; ++k) {
      if (core.tick(k, 0.001 * std::sin(1e-3 * static_cast<double>(k)), s) != nl::TickResult::kOk) break;
      if (s.flags & nl::kFlagThetaApplied) ++flagged;
      if (applied_at == 0 && s.theta_seq == 1) applied_at = k;
    }
    allocs = count.count();
  }
  EXPECT_EQ(allocs, 0u) << "heap allocations in ClosedLoop::tick";
  EXPECT_EQ(applied_at, 5000u);
  EXPECT_EQ(core.theta_sequence(), 2u);
  EXPECT_EQ(flagged, 2u);
  EXPECT_EQ(core.theta_applied(), 2u);
}

TEST(ClosedLoop, OnArrivalAppliesAtTheNextTickAndNonFiniteInputIsReported) {
  nl::CoreConfig c;
  c.policy = nl::ApplyPolicy::kOnArrival;
  nl::ClosedLoop core(c, nc::table1::kWithoutPayload);
  nl::LoopSample s;
  ASSERT_EQ(core.tick(0, 0.0, s), nl::TickResult::kOk);
  ASSERT_TRUE(core.offer(update_for(nc::table1::kWithPayload, 7, 1000000)));
  ASSERT_EQ(core.tick(1, 0.0, s), nl::TickResult::kOk);
  EXPECT_EQ(s.theta_seq, 7u);  // valid_from far ahead: realtime applies it on arrival
  EXPECT_EQ(core.tick(2, std::numeric_limits<double>::quiet_NaN(), s), nl::TickResult::kNonFiniteInput);
}

TEST(ClosedLoop, RefusesAnUnusableInitialEstimate) {
  nl::CoreConfig c;
  EXPECT_THROW(nl::ClosedLoop(c, {-2.33e6, 131, 21.9e6}), std::invalid_argument);
  c.harmonics = 99;
  EXPECT_THROW(nl::ClosedLoop(c, nc::table1::kWithoutPayload), std::invalid_argument);
}

TEST(ThetaGate, VerdictsForEachKindOfThetaC) {
  const auto spec = nc::DesignSpec::paper();
  nl::ThetaGate gate(spec, 42, nc::table1::kWithoutPayload, 1000);
  nc::SylvesterMapper m(spec);
  nl::ThetaProposal p;
  p.run_id = 42;
  p.seq = 1;
  p.valid_from = 500;
  p.estimate = {2.2e6, 131, 21e6};
  ASSERT_EQ(m.map(p.estimate, p.theta), nc::MapStatus::kOk);
  nl::ThetaUpdate u;
  nl::ThetaProposal other = p;
  other.run_id = 41;
  EXPECT_EQ(gate.admit(other, "A", 0, u), nl::ThetaVerdict::kOtherRun);
  nl::ThetaProposal far = p;
  far.valid_from = 5000;
  EXPECT_EQ(gate.admit(far, "A", 0, u), nl::ThetaVerdict::kBeyondHorizon);
  nl::ThetaProposal bad = p;
  bad.theta.theta1[0] = NAN;
  EXPECT_EQ(gate.admit(bad, "A", 0, u), nl::ThetaVerdict::kCheckFailed);
  EXPECT_EQ(gate.check_detail(), nc::ThetaCheck::kNonFinite);
  nl::ThetaProposal jump = p;
  jump.estimate = {2.33e6 * 3, 131, 21.9e6};
  ASSERT_EQ(m.map(jump.estimate, jump.theta), nc::MapStatus::kOk);
  EXPECT_EQ(gate.admit(jump, "A", 0, u), nl::ThetaVerdict::kJump);
  EXPECT_EQ(gate.admit(p, "A", 0, u), nl::ThetaVerdict::kAccepted);
  EXPECT_EQ(gate.bound(), "A");
  EXPECT_EQ(u.seq, 1u);
  EXPECT_EQ(u.valid_from, 500u);
  EXPECT_EQ(gate.admit(p, "A", 0, u), nl::ThetaVerdict::kStale);  // the same sequence again
  nl::ThetaProposal next = p;
  next.seq = 2;
  EXPECT_EQ(gate.admit(next, "B", 0, u), nl::ThetaVerdict::kForeign);  // a second estimator
  gate.unbind();                                                       // A was declared lost
  EXPECT_EQ(gate.admit(next, "B", 0, u), nl::ThetaVerdict::kAccepted);
  EXPECT_EQ(gate.bound(), "B");
}

TEST(TrackingMetrics, ClosedFormsAndTheSlidingWindowForgets) {
  nl::TrackingMetrics m(/*window_from=*/1000, /*bucket_samples=*/100);
  // r = 2 (RMS 2), y_m = 1: e = 0.5 for k < 1000, then 0.1.
  for (std::uint64_t k = 0; k < 10000; ++k) m.add(k, 2.0, 1.0, k < 1000 ? 1.5 : 1.1);
  EXPECT_NEAR(m.final_window().rmse_um, 0.1, 1e-12);
  EXPECT_NEAR(m.final_window().rmse_rel, 0.05, 1e-12);
  EXPECT_NEAR(m.final_window().max_err_um, 0.1, 1e-12);
  EXPECT_NEAR(m.final_window().max_err_rel, 0.1, 1e-12);
  EXPECT_EQ(m.final_window().samples, 9000u);
  EXPECT_NEAR(m.whole_run().rmse_um, std::sqrt((1000 * 0.25 + 9000 * 0.01) / 10000.0), 1e-12);
  EXPECT_NEAR(m.whole_run().max_err_um, 0.5, 1e-12);
  EXPECT_NEAR(m.sliding().rmse_um, 0.1, 1e-12);  // the last 40 x 100 samples: e = 0.1 only
  EXPECT_EQ(m.sliding().samples, 4000u);
}

TEST(RunSpec, PresetsReferencesAndRanges) {
  EXPECT_FALSE(nl::preset("payload-step").payload_at_start);
  EXPECT_TRUE(nl::preset("stationary-3").payload_at_start);
  EXPECT_DOUBLE_EQ(nl::preset("stationary-3").amplitude_um, 6.0);
  nl::RunSpec s;
  s.reference = nl::ReferenceKind::kSine;
  s.amplitude_um = 2.0;
  s.fr_hz = 10.0;
  EXPECT_NEAR(nl::reference(s, 0.025), 2.0, 1e-12);
  s.duration_s = 0.0;
  EXPECT_THROW(nl::validate(s), std::invalid_argument);  // offline runs end
  EXPECT_NO_THROW(nl::validate(s, true));                 // the services run until stopped
  EXPECT_TRUE(s.unlimited());
  s.amplitude_um = -1.0;
  try {
    nl::validate(s, true);
    FAIL();
  } catch (const std::invalid_argument& e) {
    EXPECT_NE(std::string(e.what()).find("experiment.amplitude_um = -1"), std::string::npos) << e.what();
  }
  EXPECT_THROW(nl::parse_reference_kind("square"), std::invalid_argument);
}
