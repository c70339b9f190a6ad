// An offline raster scan on the twin of a two-axis stage (common/sim/scan.hpp): every axis
// starts on the same sample and the slow axis steps on each line's first sample (in the loop's
// own references); the grating's pitch is in the image; one axis's fault stops every axis and
// names it.
#include "sim/scan.hpp"

#include <cmath>
#include <cstdio>
#include <functional>
#include <stdexcept>
#include <string>
#include <vector>

#include <gtest/gtest.h>

#include "control/mrc_design.hpp"
#include "scan/analysis.hpp"

namespace nanomrac::sim {
namespace {

scan::RasterSpec raster(int lines, int pixels) {
  scan::RasterSpec r;
  r.lines = lines;
  r.pixels = pixels;
  r.turnaround = 0.1;
  r.frames = 1;
  return r;
}

TEST(Scan, EveryAxisStartsOnTheSameSampleAndTheSlowAxisStepsOnLineStarts) {
  const ScanConfig c = stage_scan(SimConfig{}, raster(6, 64));
  const scan::Trajectory t(c.trajectory);
  const std::uint64_t k0 = t.lead_in(), L = t.samples_per_line();
  std::vector<double> rx, ry;
  const ScanResult res = scan(c, {}, [&](std::uint64_t, const loop::LoopSample* s) {
    rx.push_back(s[0].r);
    ry.push_back(s[1].r);
  });
  ASSERT_FALSE(res.diverged) << res.diverged_what;
  // The stage holds past the trajectory's end while the imager's last line completes.
  ASSERT_GE(rx.size(), t.length());
  EXPECT_EQ(rx.size(), res.samples);
  // Both axes leave the lead-in on sample k0: x at its left turning point, y on row 0.
  EXPECT_EQ(rx[k0], -3.0);
  EXPECT_DOUBLE_EQ(ry[k0], t.row_y_um(0));
  EXPECT_NE(rx[k0 - 1], -3.0);
  std::vector<std::uint64_t> steps;
  for (std::uint64_t k = k0 + 1; k < ry.size(); ++k)
    if (ry[k] != ry[k - 1]) steps.push_back(k);
  std::vector<std::uint64_t> want;
  for (std::uint64_t n = 1; n < 6; ++n) want.push_back(k0 + n * L);
  EXPECT_EQ(steps, want) << "the slow axis steps on each line's first sample and nowhere else";
  ASSERT_EQ(res.frames.size(), 1u);
  EXPECT_EQ(res.lines.size(), 6u);
  EXPECT_GT(res.axes[0].theta_applied, 0u);
  EXPECT_GT(res.axes[1].theta_applied, 0u);
}

// 48 lines of 256 pixels at 50 Hz over 6 um on the 1 um grating: the pitch measured from the
// image placed at the measured positions within 1 % of the grating's; the figures of merit said.
TEST(Scan, TheGratingsPitchIsInTheImage) {
  const ScanConfig c = stage_scan(SimConfig{}, raster(48, 256));
  const ScanResult res = scan(c);
  ASSERT_FALSE(res.diverged) << res.diverged_what;
  ASSERT_EQ(res.frames.size(), 1u);
  const scan::Trajectory t(c.trajectory);
  const scan::Frame& f = res.frames[0];
  const scan::PitchResult trace = scan::grating_pitch(f.trace_meas, t.linear_start_um(), t.pixel_um());
  const scan::PitchResult cmd = scan::grating_pitch(f.trace_cmd, t.linear_start_um(), t.pixel_um());
  std::printf("[test] 2-axis scan 48 x 256 at 50 Hz, 6 um: pitch %.4f um (measured positions), %.4f um (commanded); "
              "fast-axis RMS error %.4f um (%.2f %% of the range), max %.4f um; trace/retrace mismatch %.2f px; "
              "slow settling mean %.3f ms, max %.3f ms, %u unsettled; usable %.3f\n",
              trace.pitch_um, cmd.pitch_um, f.m.rms_err_um, f.m.rms_err_pct, f.m.max_err_um, f.m.mismatch_px,
              1e3 * f.m.settle_mean_s, 1e3 * f.m.settle_max_s, f.m.unsettled, f.m.usable_fraction);
  EXPECT_NEAR(trace.pitch_um, 1.0, 0.01);
  EXPECT_GE(trace.rows, 40);
  EXPECT_LT(f.m.rms_err_pct, 5.0);
}

// The frame: 256 x 256 at 50 Hz over 6 um with the harmonic feedforward (8 odd
// harmonics). The fast axis tracks within 0.3 % of the range; the pitch is within 1 %; trace
// and retrace coincide within 0.5 px in the images by commanded and by measured position,
// because the imager is told the design's delays (imager_timing: Wm's and the hold's, the
// sensor's) — without them the same scan's images lie ~11 px apart (modulo the grating's
// 45 px period).
TEST(Scan, WithTheFeedforwardAndTheDesignsDelaysTraceAndRetraceCoincide) {
  ScanConfig c = stage_scan(SimConfig{}, raster(256, 256));
  c.axes[0].harmonics = 8;
  const scan::Trajectory t(c.trajectory);
  const ScanResult res = scan(c);
  ASSERT_FALSE(res.diverged) << res.diverged_what;
  ASSERT_EQ(res.frames.size(), 1u);
  const scan::Frame& f = res.frames[0];
  const scan::PitchResult pitch = scan::grating_pitch(f.trace_meas, t.linear_start_um(), t.pixel_um());
  std::printf("[test] 256 x 256 at 50 Hz + feedforward: RMS error %.3f %% of the range, pitch %.4f um, mismatch %.3f px "
              "(commanded), %.3f px (measured)\n",
              f.m.rms_err_pct, pitch.pitch_um, f.m.mismatch_px, f.m.mismatch_measured_px);
  EXPECT_LE(f.m.rms_err_pct, 0.3);
  EXPECT_NEAR(pitch.pitch_um, 1.0, 0.01);
  EXPECT_LE(std::abs(f.m.mismatch_px), 0.5);
  EXPECT_LE(std::abs(f.m.mismatch_measured_px), 0.5);
  c.delay_compensation = false;
  const ScanResult raw = scan(c);
  ASSERT_EQ(raw.frames.size(), 1u);
  std::printf("[test] the same without the delays: mismatch %.3f px (commanded), %.3f px (measured)\n",
              raw.frames[0].m.mismatch_px, raw.frames[0].m.mismatch_measured_px);
  EXPECT_GT(std::abs(raw.frames[0].m.mismatch_px), 5.0);
  EXPECT_GT(std::abs(raw.frames[0].m.mismatch_measured_px), 5.0);
}

// Wm's unit-step response at times t (s), by RK4 on its companion form in s/omega_n with 40
// steps per sample: an independent check of the loop's own y_m.
std::vector<double> wm_step(const control::TransferFunction& wm, double h, std::size_t n) {
  const int N = wm.den().degree();
  const double lead = wm.den().coeff(N), g = wm.num().coeff(0) / lead, dt = wm.omega_n() * h / 40.0;
  std::vector<double> d(N);
  for (int i = 0; i < N; ++i) d[i] = wm.den().coeff(i) / lead;
  auto f = [&](const std::vector<double>& x) {
    std::vector<double> dx(N);
    for (int i = 0; i + 1 < N; ++i) dx[i] = x[i + 1];
    double acc = g;
    for (int i = 0; i < N; ++i) acc -= d[i] * x[i];
    dx[N - 1] = acc;
    return dx;
  };
  std::vector<double> x(N, 0.0), out;
  for (std::size_t k = 0; k < n; ++k) {
    out.push_back(x[0]);
    for (int q = 0; q < 40; ++q) {
      auto add = [&](const std::vector<double>& a, const std::vector<double>& b, double c) {
        std::vector<double> r(N);
        for (int i = 0; i < N; ++i) r[i] = a[i] + c * b[i];
        return r;
      };
      const auto k1 = f(x), k2 = f(add(x, k1, dt / 2)), k3 = f(add(x, k2, dt / 2)), k4 = f(add(x, k3, dt));
      for (int i = 0; i < N; ++i) x[i] += dt / 6 * (k1[i] + 2 * k2[i] + 2 * k3[i] + k4[i]);
    }
  }
  return out;
}

// A 1 um step of axis x: the loop's reference model y_m settles to +-1 % as Wm's own step
// response does (simulated independently here: one sample later, as r steps on the move's
// second sample), and the stage follows it; a jerk-limited move settles after its profile.
// The figures (docs/scanning.md): the stage's settling beside the reference model's.
TEST(Scan, AStepSettlesAsTheReferenceModelAndTheStageFollows) {
  const double h = 1.0 / 40000.0;
  for (const bool step : {true, false}) {
    const scan::MoveLimits lim = step ? kStepLimits : scan::MoveLimits{};
    const ScanConfig c = axis_move(SimConfig{}, 0, 1.0, lim, 0.03);
    const scan::Trajectory t(c.trajectory);
    std::vector<double> r, ym, y;
    const ScanResult res = scan(c, {}, [&](std::uint64_t, const loop::LoopSample* s) {
      r.push_back(s[0].r);
      ym.push_back(s[0].ym);
      y.push_back(s[0].y);
    });
    ASSERT_FALSE(res.diverged) << res.diverged_what;
    EXPECT_TRUE(res.frames.empty());
    const std::size_t k0 = t.lead_in();
    const double t_r = scan::settle_time_s(r, k0, 1.0, 0.01, 40000.0);
    const double t_m = scan::settle_time_s(ym, k0, 1.0, 0.01, 40000.0);
    const double t_y = scan::settle_time_s(y, k0, 1.0, 0.01, 40000.0);
    std::printf("[test] 1 um %s of x: settles to +-1 %% in %.3f ms (reference model %.3f ms, profile %.3f ms)\n",
                step ? "step" : "jerk-limited move", 1e3 * t_y, 1e3 * t_m, 1e3 * t_r);
    ASSERT_TRUE(std::isfinite(t_y) && std::isfinite(t_m));
    if (step) {
      EXPECT_DOUBLE_EQ(r[k0], 0.0);
      EXPECT_DOUBLE_EQ(r[k0 + 1], 1.0);
      const std::vector<double> s = wm_step(control::reference_model(c.axes[0].estimator.spec).Wm(), h, 400);
      const double t_wm = scan::settle_time_s(s, 0, 1.0, 0.01, 40000.0);
      EXPECT_NEAR(t_m, h + t_wm, 1.01 * h) << "Wm alone: " << t_wm;
      for (std::size_t n = 0; n < 200; ++n) EXPECT_NEAR(ym[k0 + 1 + n], s[n], 2e-3) << "sample " << n;
    } else {
      EXPECT_GT(t_r, 1e-3);  // a profile of its own
      EXPECT_GE(t_m, t_r);
    }
    // The stage settles within twice the reference model's time.
    EXPECT_LT(t_y, 2.0 * t_m);
  }
}

// A stage of three axes (stage.axes 3): a step of z is z's move, on z's own plant with its design
// on its own model, while x and y hold; on a stage of two axes, z is refused by name (a move, a
// table, a waveform).
TEST(Scan, AThirdAxisMovesOnItsOwnPlantAndATwoAxisStageHasNone) {
  SimConfig x;
  x.stage.axes = 3;
  x.stage.axis[2].before.b0 *= 1.2;
  const ScanConfig c = axis_move(x, 2, 1.0, kStepLimits, 0.03);
  ASSERT_EQ(c.axes.size(), 3u);
  EXPECT_EQ(c.trajectory.axes, 3);
  EXPECT_EQ(c.axes[2].twin.before.b0, x.stage.axis[2].before.b0);
  EXPECT_EQ(c.axes[2].experiment.initial_estimate->b0, x.stage.axis[2].before.b0);
  std::vector<std::array<double, 3>> r, y;
  const ScanResult res = scan(c, {}, [&](std::uint64_t, const loop::LoopSample* s) {
    r.push_back({s[0].r, s[1].r, s[2].r});
    y.push_back({s[0].y, s[1].y, s[2].y});
  });
  ASSERT_FALSE(res.diverged) << res.diverged_what;
  ASSERT_EQ(res.axes.size(), 3u);
  const std::size_t k0 = scan::Trajectory(c.trajectory).lead_in();
  EXPECT_EQ(r[k0 + 1][2], 1.0);
  EXPECT_EQ(r.back()[0], 0.0);
  EXPECT_EQ(r.back()[1], 0.0);
  EXPECT_NEAR(y.back()[2], 1.0, 0.01);
  EXPECT_LT(std::abs(y.back()[0]), 0.01);
  // The same step offline through the run's keys (scan_config): the same samples.
  x.experiment.reference = loop::ReferenceKind::kMove;
  x.experiment.move_axis = loop::StageAxis::kZ;
  x.experiment.step = true;
  x.experiment.distance_um = 1.0;
  std::vector<double> z2;
  scan(scan_config(x), {}, [&](std::uint64_t, const loop::LoopSample* s) { z2.push_back(s[2].y); });
  ASSERT_EQ(z2.size(), y.size());
  for (std::size_t k = 0; k < y.size(); ++k) ASSERT_EQ(z2[k], y[k][2]) << k;
  // Two axes: no z.
  x.stage.axes = 2;
  const auto refused = [](const std::function<void()>& f) {
    try {
      f();
    } catch (const std::invalid_argument& e) {
      return std::string(e.what());
    }
    return std::string("(accepted)");
  };
  EXPECT_EQ(refused([&] { (void)scan_config(x); }), "experiment.move_axis = z: the stage has 2 axes (stage.axes = 2)");
  x.experiment.reference = loop::ReferenceKind::kTable;
  x.experiment.table_z = 42;
  EXPECT_EQ(refused([&] { (void)scan_config(x); }), "experiment.table_z = 42: the stage has 2 axes (stage.axes = 2)");
  std::array<scan::AxisWave, scan::kMaxAxes> w{};
  w[2].kind = scan::WaveKind::kMove;
  w[2].hold_um = 1.0;
  EXPECT_EQ(refused([&] { (void)axis_waves(x, w, 0.01); }).rfind("axis z: a waveform on a stage of 2 axes", 0), 0u);
  x.stage.axes = 4;
  EXPECT_EQ(refused([&] { (void)stage_scan(x, scan::RasterSpec{}); }), "stage.axes = 4 is out of range [2, 3]");
}

// A line rate the loop cannot follow is refused at configure time: the reference model alone
// (which the MRC makes y follow) draws the raster's linear part further off than 1 % of the
// range. Its figure falls with the line rate and with a wider turnaround; on a pure ramp (no
// turnaround transient left in the linear part: a long line) it vanishes, the delay being
// exactly the imager's.
TEST(Scan, ALineRateTheLoopCannotFollowIsRefusedWithTheReason) {
  const control::DesignSpec spec = SimConfig{}.estimator.spec;
  auto err = [&](double rate, double phi) {
    scan::RasterSpec r = raster(4, 32);
    r.line_rate_hz = rate;
    r.turnaround = phi;
    ScanConfig c = stage_scan(SimConfig{}, r);
    return reference_model_error_pct(scan::Trajectory(c.trajectory), 0, spec);
  };
  const double e5 = err(5, 0.1), e50 = err(50, 0.1), e100 = err(100, 0.1), e200 = err(200, 0.1), e200w = err(200, 0.3);
  std::printf("[test] the reference model's own RMS error over the linear part: 5 Hz %.4f %%, 50 Hz %.3f %%, 100 Hz %.3f %%, "
              "200 Hz %.3f %% (turnaround 0.3: %.3f %%)\n", e5, e50, e100, e200, e200w);
  EXPECT_LT(e5, 1e-3);
  EXPECT_LT(e50, e100);
  EXPECT_LT(e100, kMaxReferenceModelErrorPct);
  EXPECT_GT(e200, kMaxReferenceModelErrorPct);
  EXPECT_LT(e200w, e200);
  scan::RasterSpec r = raster(4, 32);
  r.line_rate_hz = 200;
  try {
    validate(stage_scan(SimConfig{}, r));
    ADD_FAILURE() << "200 Hz taken";
  } catch (const std::invalid_argument& e) {
    const std::string m = e.what();
    EXPECT_NE(m.find("raster.line_rate_hz = 200: the loop cannot follow it"), std::string::npos) << m;
    EXPECT_NE(m.find("beyond 1 %"), std::string::npos) << m;
  }
  r.turnaround = 0.3;
  EXPECT_NO_THROW(validate(stage_scan(SimConfig{}, r)));
}

TEST(Scan, AFaultOnOneAxisStopsEveryAxisAndNamesIt) {
  ScanConfig c = stage_scan(SimConfig{}, raster(8, 64));
  c.axes[1].guard.max_position_um = 2.0;  // the slow axis's rows reach 2.6 um
  const ScanResult res = scan(c);
  ASSERT_TRUE(res.diverged);
  EXPECT_EQ(res.diverged_what.rfind("axis y: loop: guard: position", 0), 0u) << res.diverged_what;
  EXPECT_LT(res.samples, scan::Trajectory(c.trajectory).length());
  ScanConfig endless = stage_scan(SimConfig{}, raster(8, 64));
  endless.trajectory.raster->frames = 0;
  EXPECT_THROW(scan(endless), std::invalid_argument);
}

}  // namespace
}  // namespace nanomrac::sim
