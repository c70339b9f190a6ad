// Trajectories (common/scan/trajectory.hpp) against their closed forms: the jerk-limited
// move's phase times and bounds, the raster's triangle, turnarounds, rows, events and
// synchronised start, tables and sines; refusals name the bad value; at() never allocates.
#include "scan/trajectory.hpp"

#include <cmath>
#include <stdexcept>
#include <string>
#include <vector>

#include <gtest/gtest.h>

#include "support/alloc_counter.hpp"

namespace nanomrac::scan {
namespace {

constexpr double kFs = 40000.0;

std::string refusal(const TrajectorySpec& s) {
  try {
    Trajectory t(s);
  } catch (const std::invalid_argument& e) {
    return e.what();
  }
  return "";
}

TrajectorySpec raster_spec(RasterSpec r, int axes = 2) {
  TrajectorySpec s;
  s.fs = kFs;
  s.axes = axes;
  s.raster = r;
  return s;
}

// ---- Move --------------------------------------------------------------------------------

struct MoveCase {
  double d;
  const char* what;
};

// The three regimes of the S-curve with V = 1000 um/s, A = 5e5 um/s^2, J = 1e9 um/s^3
// (V J = 1e12 >= A^2: A is reachable before V): a long move cruises at V (D >= V (V/A + A/J)
// = 2.5 um), a middle one reaches A but not V (D >= 2 A^3/J^2 = 0.25 um), a short one neither.
TEST(Move, TheThreeRegimesHaveTheirClosedFormTimesAndKeepEveryBound) {
  const MoveLimits lim{1000.0, 5.0e5, 1.0e9};
  for (const MoveCase c : {MoveCase{5.0, "cruise"}, MoveCase{1.0, "A reached, V not"}, MoveCase{0.1, "neither"}}) {
    SCOPED_TRACE(c.what);
    const Move m(1.0, 1.0 + c.d, lim);
    const double V = lim.v_um_s, A = lim.a_um_s2, J = lim.j_um_s3;
    if (c.d == 5.0) {
      EXPECT_NEAR(m.duration(), c.d / V + V / A + A / J, 1e-15);  // T = D/V + V/A + A/J
      EXPECT_GT(m.tv(), 0.0);
    } else if (c.d == 1.0) {
      EXPECT_EQ(m.tj(), A / J);
      EXPECT_EQ(m.tv(), 0.0);
      EXPECT_NEAR(A * (m.ta() - m.tj()) * m.ta(), c.d, 1e-12);  // D = A (Ta - Tj) Ta
      EXPECT_GT(m.ta(), 2.0 * m.tj());                           // a constant-A phase
    } else {
      EXPECT_NEAR(m.duration(), 4.0 * std::cbrt(c.d / (2.0 * J)), 1e-15);  // T = 4 (D/2J)^(1/3)
    }
    // Dense sampling: monotone, within the bounds, the velocity the derivative of the position.
    const int n = 20000;
    double prev = m.at(0.0), vmax = 0.0, amax = 0.0;
    for (int i = 1; i <= n; ++i) {
      const double t = m.duration() * i / n, dt = m.duration() / n;
      const double x = m.at(t);
      EXPECT_GE(x, prev - 1e-12) << "t " << t;
      EXPECT_NEAR((x - prev) / dt, m.velocity(t - dt / 2.0), 1e-3 * V) << "t " << t;
      vmax = std::max(vmax, std::abs(m.velocity(t)));
      amax = std::max(amax, std::abs(m.acceleration(t)));
      prev = x;
    }
    EXPECT_LE(vmax, V * (1.0 + 1e-12));
    EXPECT_LE(amax, A * (1.0 + 1e-12));
    if (c.d == 5.0) {
      EXPECT_NEAR(vmax, V, 1e-3 * V);
    }
    if (c.d == 1.0) {
      EXPECT_NEAR(amax, A, 1e-9 * A);
      EXPECT_NEAR(vmax, A * (m.ta() - m.tj()), 1e-3 * V);  // the peak velocity, below V
      EXPECT_LT(vmax, V);
    }
    if (c.d == 0.1) {
      EXPECT_LT(amax, A);
    }
    // The jerk: the acceleration changes at most J per unit time.
    for (int i = 1; i <= n; ++i) {
      const double t0 = m.duration() * (i - 1) / n, t1 = m.duration() * i / n;
      EXPECT_LE(std::abs(m.acceleration(t1) - m.acceleration(t0)), J * (t1 - t0) * (1.0 + 1e-9) + 1e-6);
    }
    EXPECT_EQ(m.at(m.duration()), 1.0 + c.d);
    EXPECT_EQ(m.at(-1.0), 1.0);
    // Backwards: the mirror image.
    const Move back(1.0 + c.d, 1.0, lim);
    for (double f : {0.1, 0.37, 0.5, 0.81})
      EXPECT_NEAR(back.at(f * m.duration()) - (1.0 + c.d), -(m.at(f * m.duration()) - 1.0), 1e-12);
  }
}

TEST(Move, ANoMoveTakesNoTimeAndBadBoundsAreNamed) {
  EXPECT_EQ(Move(2.0, 2.0, MoveLimits{}).duration(), 0.0);
  EXPECT_EQ(Move(2.0, 2.0, MoveLimits{}).at(1.0), 2.0);
  try {
    Move(0.0, 1.0, MoveLimits{0.0, 1.0, 1.0});
    FAIL() << "a zero velocity bound was accepted";
  } catch (const std::invalid_argument& e) {
    EXPECT_NE(std::string(e.what()).find("move limits.v_um_s = 0"), std::string::npos) << e.what();
  }
}

// ---- Raster ------------------------------------------------------------------------------

// 50 Hz at 40 kHz, 6 um, no turnaround: x(i) = -3 + 6 i / 400 on the trace, mirrored on
// the retrace; the lead-in brings the fast axis from 0 to -3 first.
TEST(Raster, TheFastAxisIsATriangleOverItsRange) {
  RasterSpec r;
  r.lines = 4;
  r.pixels = 100;
  const Trajectory t(raster_spec(r));
  ASSERT_EQ(t.samples_per_line(), 800u);
  EXPECT_DOUBLE_EQ(t.fast_velocity_um_s(), 6.0 / 0.01);
  EXPECT_DOUBLE_EQ(t.usable_fraction(), 1.0);
  Point p;
  Events e;
  const std::uint64_t k0 = t.lead_in();
  EXPECT_GT(k0, 0u);
  for (std::uint32_t i = 0; i < 1600; ++i) {
    t.at(k0 + i, p, e);
    const std::uint32_t in = i % 800, tr = in <= 400 ? in : 800 - in;
    EXPECT_NEAR(p.r[0], -3.0 + 6.0 * tr / 400.0, 1e-12) << "sample " << i;
  }
  t.at(k0, p, e);
  EXPECT_EQ(p.r[0], -3.0);
  t.at(k0 + 400, p, e);
  EXPECT_NEAR(p.r[0], 3.0, 1e-12);
}

// Rounded turnarounds (phi = 0.2): position and velocity continuous, the linear part at
// v = R/(H - tau/2), the usable fraction (H - tau)/(H - tau/2), the excursion still R.
TEST(Raster, RoundedTurnaroundsJoinTheLinearPartsSmoothly) {
  RasterSpec r;
  r.turnaround = 0.2;
  r.lines = 2;
  const Trajectory t(raster_spec(r));
  const double H = 0.01, tau = 0.2 * H, v = 6.0 / (H - tau / 2.0), h = 1.0 / kFs;
  EXPECT_DOUBLE_EQ(t.fast_velocity_um_s(), v);
  EXPECT_DOUBLE_EQ(t.usable_fraction(), (H - tau) / (H - tau / 2.0));
  Point p;
  Events e;
  std::vector<double> x;
  for (std::uint32_t i = 0; i <= 1600; ++i) {
    t.at(t.lead_in() + i, p, e);
    x.push_back(p.r[0]);
  }
  double lo = 1e9, hi = -1e9;
  for (std::size_t i = 1; i + 1 < x.size(); ++i) {
    lo = std::min(lo, x[i]);
    hi = std::max(hi, x[i]);
    const double v1 = (x[i] - x[i - 1]) / h, v2 = (x[i + 1] - x[i]) / h;
    EXPECT_LE(std::abs(v1), v * (1.0 + 1e-9)) << i;
    // Velocity continuous: it changes by at most a h per sample (a = 2v/tau).
    EXPECT_LE(std::abs(v2 - v1), 2.0 * v / tau * h * (1.0 + 1e-6)) << i;
    const double in = std::fmod(static_cast<double>(i), 400.0) * h;  // time within the half-line
    if (in > tau / 2.0 + h && in < H - tau / 2.0 - h) {
      EXPECT_NEAR(std::abs(v1), v, 1e-6 * v) << i;
    }
  }
  EXPECT_DOUBLE_EQ(lo, -3.0);
  EXPECT_NEAR(hi, 3.0, 1e-12);
}

// The synchronised start and the staircase: both axes in the lead-in until the same sample;
// from it the fast axis at its left turning point and the slow axis on row 0; the slow axis
// steps by S/N on each line's first sample and nowhere else; frame 2 scans the rows back
// (no step between frames); line-start events on exactly those samples.
TEST(Raster, EveryAxisStartsOnTheSameSampleAndTheSlowStepsLandOnLineStarts) {
  RasterSpec r;
  r.lines = 8;
  r.pixels = 64;
  r.frames = 2;
  r.slow_range_um = 4.0;
  TrajectorySpec s = raster_spec(r, 3);
  s.start_um = {1.0, -2.0, 0.5};
  s.waves[2].kind = WaveKind::kHold;
  s.waves[2].hold_um = 0.25;
  const Trajectory t(s);
  const std::uint64_t k0 = t.lead_in(), L = t.samples_per_line();
  ASSERT_EQ(t.length(), k0 + 2 * 8 * L);
  Point p, prev;
  Events e;
  t.at(0, prev, e);
  EXPECT_EQ(prev.r[0], 1.0);
  EXPECT_EQ(prev.r[1], -2.0);
  EXPECT_EQ(prev.r[2], 0.5);
  std::vector<std::uint64_t> steps, starts;
  for (std::uint64_t k = 1; k < t.length() + 10; ++k) {
    t.at(k, p, e);
    EXPECT_EQ(e.lead_in, k < k0) << k;
    if (k == k0) {
      EXPECT_EQ(p.r[0], -3.0);
      EXPECT_DOUBLE_EQ(p.r[1], t.row_y_um(0));
      EXPECT_DOUBLE_EQ(t.row_y_um(0), -2.0 + 0.25);
      EXPECT_EQ(p.r[2], 0.25);
    }
    if (k > k0 && p.r[1] != prev.r[1]) {
      steps.push_back(k);
      EXPECT_NEAR(std::abs(p.r[1] - prev.r[1]), 4.0 / 8.0, 1e-12) << k;
    }
    if (e.line_start) starts.push_back(k);
    EXPECT_EQ(e.done, k >= t.length()) << k;
    prev = p;
  }
  // Rows 0..7 up, then 7..0 down: 7 steps up, none between the frames, 7 down.
  std::vector<std::uint64_t> want_steps, want_starts;
  for (std::uint64_t n = 0; n < 16; ++n) {
    want_starts.push_back(k0 + n * L);
    if (n != 0 && n != 8) want_steps.push_back(k0 + n * L);
  }
  EXPECT_EQ(steps, want_steps);
  EXPECT_EQ(starts, want_starts);
  t.at(k0 + 8 * L + 5, p, e);
  EXPECT_EQ(e.frame, 1u);
  EXPECT_EQ(e.row, 7u);
  // Done: the fast axis holds its left turning point, the slow axis the last row (row 0).
  t.at(t.length() + 1000, p, e);
  EXPECT_TRUE(e.done);
  EXPECT_EQ(p.r[0], -3.0);
  EXPECT_DOUBLE_EQ(p.r[1], t.row_y_um(0));
}

// Pixel events: per line P on the trace in ascending order and P on the retrace in
// descending order, each on the sample nearest to its centre (the commanded x within half a
// sample's travel of the pixel's centre), the retrace's the mirror of the trace's.
TEST(Raster, EachPixelCentreIsAnEventOnTraceAndRetrace) {
  RasterSpec r;
  r.turnaround = 0.1;
  r.lines = 2;
  r.pixels = 256;
  const Trajectory t(raster_spec(r));
  const std::uint64_t k0 = t.lead_in(), L = t.samples_per_line();
  const double half_step = t.fast_velocity_um_s() / kFs / 2.0;
  Point p;
  Events e;
  for (std::uint64_t line = 0; line < 2; ++line) {
    std::vector<int> trace, retrace;
    for (std::uint64_t i = 0; i < L; ++i) {
      t.at(k0 + line * L + i, p, e);
      EXPECT_EQ(e.line, line);
      EXPECT_EQ(e.retrace, i >= L / 2) << i;
      if (e.pixel < 0) continue;
      (e.retrace ? retrace : trace).push_back(e.pixel);
      EXPECT_NEAR(p.r[0], t.pixel_x_um(e.pixel), half_step * (1.0 + 1e-9)) << "pixel " << e.pixel << " sample " << i;
      EXPECT_EQ(t.pixel_samples()[e.pixel], e.retrace ? L - i : i);
    }
    ASSERT_EQ(trace.size(), 256u);
    ASSERT_EQ(retrace.size(), 256u);
    for (int q = 0; q < 256; ++q) {
      EXPECT_EQ(trace[q], q);
      EXPECT_EQ(retrace[q], 255 - q);
    }
  }
  // A line's events at once (what the loop publishes as the line begins): its first sample and
  // each pixel centre's, from the pixel's sample offset (trace i, retrace L - i).
  for (std::uint64_t line = 0; line < 2; ++line) {
    const LineEvents ev = t.line_events(line);
    EXPECT_EQ(ev.first_k, k0 + line * L);
    EXPECT_EQ(ev.row, line);
    ASSERT_EQ(ev.trace_k.size(), 256u);
    for (int q = 0; q < 256; ++q) {
      EXPECT_EQ(ev.trace_k[q], ev.first_k + t.pixel_samples()[q]) << q;
      EXPECT_EQ(ev.retrace_k[q], ev.first_k + L - t.pixel_samples()[q]) << q;
    }
  }
  EXPECT_THROW((void)t.line_events(2), std::invalid_argument);  // after the scan
  // The pixels tile the linear part: the first's left edge and the last's right edge are the
  // linear part's ends.
  const double w = t.pixel_x_um(1) - t.pixel_x_um(0);
  EXPECT_NEAR(t.pixel_x_um(255) - t.pixel_x_um(0) + w, 6.0 * t.usable_fraction(), 1e-12);
}

// A continuous ramp: the slow axis rises through each row over its line (no steps), S/N per
// line, and the frames alternate.
TEST(Raster, ARampRisesThroughEachRowWithoutSteps) {
  RasterSpec r;
  r.lines = 4;
  r.pixels = 32;
  r.slow = SlowMode::kRamp;
  r.frames = 2;
  r.slow_range_um = 2.0;
  const Trajectory t(raster_spec(r));
  const std::uint64_t k0 = t.lead_in(), L = t.samples_per_line();
  Point p, prev;
  Events e;
  t.at(k0, prev, e);
  EXPECT_DOUBLE_EQ(prev.r[1], -1.0);  // the bottom of row 0
  for (std::uint64_t k = k0 + 1; k <= t.length(); ++k) {
    t.at(k, p, e);
    EXPECT_NEAR(std::abs(p.r[1] - prev.r[1]), 0.5 / L, 1e-12) << k;  // S/N per line, evenly
    prev = p;
  }
  t.at(k0 + 4 * L, p, e);
  EXPECT_NEAR(p.r[1], 1.0, 1e-12);  // the top after frame 1, where frame 2 starts back down
  t.at(t.length(), p, e);
  EXPECT_NEAR(p.r[1], -1.0, 1e-12);
}

TEST(Raster, WhatCannotBeScannedIsRefusedWithTheReason) {
  RasterSpec r;
  r.line_rate_hz = 60.0;  // 666.67 samples per line
  EXPECT_NE(refusal(raster_spec(r)).find("raster.line_rate_hz = 60 gives 666.667 samples per line"), std::string::npos)
      << refusal(raster_spec(r));
  r.line_rate_hz = 200.0;  // 100 samples per trace for 256 pixels
  EXPECT_NE(refusal(raster_spec(r)).find("each pixel needs a sample of its own"), std::string::npos) << refusal(raster_spec(r));
  r.line_rate_hz = 50.0;
  r.fast_range_um = 120.0;
  EXPECT_NE(refusal(raster_spec(r)).find("[-60, 60] um, beyond axis x's travel [-50, 50]"), std::string::npos)
      << refusal(raster_spec(r));
  r.fast_range_um = 6.0;
  r.turnaround = 0.7;
  EXPECT_NE(refusal(raster_spec(r)).find("raster.turnaround = 0.7 is out of range [0, 0.5]"), std::string::npos);
  r.turnaround = 0.0;
  r.slow_axis = 0;
  EXPECT_NE(refusal(raster_spec(r)).find("must be two different axes"), std::string::npos);
  r.slow_axis = 1;
  EXPECT_NE(refusal(raster_spec(r, 1)).find("must be two different axes of the 1"), std::string::npos);
  EXPECT_EQ(refusal(raster_spec(r)), "");
}

// ---- Tables and sines ----------------------------------------------------------------------

TEST(Table, PointsAtTheDividerRepeatedThenHeld) {
  TrajectorySpec s;
  s.fs = kFs;
  s.waves[0].kind = WaveKind::kTable;
  s.waves[0].table.points_um = {0.0, 1.0, 2.0};
  s.waves[0].table.divider = 3;
  s.waves[0].table.repeats = 2;
  const Trajectory t(s);
  EXPECT_EQ(t.lead_in(), 0u);  // the table starts where the axis is
  EXPECT_EQ(t.length(), 18u);
  Point p;
  Events e;
  const std::vector<double> want{0, 0, 0, 1, 1, 1, 2, 2, 2, 0, 0, 0, 1, 1, 1, 2, 2, 2, 2, 2};
  for (std::uint64_t k = 0; k < want.size(); ++k) {
    t.at(k, p, e);
    EXPECT_EQ(p.r[0], want[k]) << k;
    EXPECT_EQ(e.done, k >= 18) << k;
  }
  s.waves[0].table.interpolate = true;
  const Trajectory ti(s);
  const std::vector<double> lin{0, 1 / 3.0, 2 / 3.0, 1, 4 / 3.0, 5 / 3.0, 2, 4 / 3.0, 2 / 3.0, 0, 1 / 3.0, 2 / 3.0,
                                1, 4 / 3.0, 5 / 3.0, 2, 2, 2, 2};
  for (std::uint64_t k = 0; k < lin.size(); ++k) {
    ti.at(k, p, e);
    EXPECT_NEAR(p.r[0], lin[k], 1e-15) << k;
  }
  s.waves[0].table.points_um.assign(kMaxTablePoints + 1, 0.0);
  EXPECT_NE(refusal(s).find("table: 262145 points, out of range [1, 262144]"), std::string::npos) << refusal(s);
  s.waves[0].table.points_um = {0.0, 70.0};
  EXPECT_NE(refusal(s).find("beyond axis x's travel"), std::string::npos) << refusal(s);
}

TEST(Sine, ClosedFormForItsCyclesThenHeld) {
  TrajectorySpec s;
  s.fs = kFs;
  s.waves[0].kind = WaveKind::kSine;
  s.waves[0].sine = SineSpec{2.0, 100.0, 0.0, 1.0, 3};
  const Trajectory t(s);
  EXPECT_GT(t.lead_in(), 0u);  // from 0 to the sine's first point, 1 um
  EXPECT_EQ(t.length(), t.lead_in() + 1200);
  Point p;
  Events e;
  for (std::uint64_t j = 0; j < 1200; j += 7) {
    t.at(t.lead_in() + j, p, e);
    EXPECT_EQ(p.r[0], 1.0 + 2.0 * std::sin(2.0 * M_PI * 100.0 * (static_cast<double>(j) * (1.0 / kFs))));
  }
  s.waves[0].sine.frequency_hz = 20000.0;
  EXPECT_NE(refusal(s).find("is not below fs/2 = 20000"), std::string::npos) << refusal(s);
}

// A point-to-point move as an axis's waveform: from its start at the trajectory's first
// sample (no lead-in), done after its own duration.
TEST(Move, AsAWaveformItStartsOnTheFirstSample) {
  TrajectorySpec s;
  s.fs = kFs;
  s.start_um[0] = 0.5;
  s.waves[0].kind = WaveKind::kMove;
  s.waves[0].hold_um = 1.5;
  const Trajectory t(s);
  const Move m(0.5, 1.5, s.waves[0].limits);
  EXPECT_EQ(t.lead_in(), 0u);
  EXPECT_EQ(t.length(), static_cast<std::uint64_t>(std::ceil(m.duration() * kFs)));
  Point p;
  Events e;
  for (std::uint64_t k = 0; k <= t.length(); ++k) {
    t.at(k, p, e);
    EXPECT_EQ(p.r[0], m.at(static_cast<double>(k) * (1.0 / kFs))) << k;
  }
  EXPECT_EQ(p.r[0], 1.5);
}

// ---- RT contract and purity -----------------------------------------------------------------

// at() allocates nothing, and any sample evaluates alone: backwards equals forwards, bit for bit.
TEST(Trajectory, AtNeverAllocatesAndEachSampleStandsAlone) {
  RasterSpec r;
  r.turnaround = 0.1;
  r.lines = 16;
  r.pixels = 128;
  r.frames = 0;
  TrajectorySpec s = raster_spec(r, 3);
  s.start_um = {0.3, -0.2, 0.0};
  s.waves[2].kind = WaveKind::kSine;
  s.waves[2].sine = SineSpec{0.5, 7.0, 0.3, 0.0, 0};
  const Trajectory t(s);
  EXPECT_EQ(t.length(), 0u);  // continuous
  const std::uint64_t n = 60000;
  std::vector<Point> fwd(n);
  Point p;
  Events e;
  std::size_t allocs = 0;
  {
    const testing::ScopedAllocCount count;
    for (std::uint64_t k = 0; k < n; ++k) t.at(k, fwd[k], e);
    allocs = count.count();
  }
  EXPECT_EQ(allocs, 0u);
  for (std::uint64_t k = n; k-- > 0;) {
    t.at(k, p, e);
    for (int a = 0; a < 3; ++a) {
      ASSERT_EQ(p.r[a], fwd[k].r[a]) << "sample " << k << " axis " << a;
      ASSERT_EQ(t.reference(k, a), fwd[k].r[a]) << "one axis alone, sample " << k << " axis " << a;
    }
  }
}

}  // namespace
}  // namespace nanomrac::scan
