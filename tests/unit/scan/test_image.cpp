// Scan images and their figures of merit (common/scan/image.hpp) on synthetic scans whose
// answers are known: perfect tracking reproduces the surface in both images; a pure delay of
// d samples shifts the commanded-position trace and retrace images apart by 2 v d h / w pixels
// and leaves the measured-position images in place; a known error gives its RMS and max; an
// exponential slow step settles at T ln(step/band).
#include "scan/image.hpp"

#include <cmath>
#include <functional>

#include <gtest/gtest.h>

namespace nanomrac::scan {
namespace {

constexpr double kFs = 40000.0;

// A surface with features that do not repeat within the correlation's lag range.
double bumps(double x) { return std::exp(-std::pow((x - 0.5) / 0.4, 2)) + 0.5 * std::exp(-std::pow((x + 1.2) / 0.3, 2)); }

Trajectory raster(int lines, int pixels, int frames, double turnaround = 0.1) {
  TrajectorySpec s;
  s.fs = kFs;
  s.axes = 2;
  RasterSpec r;
  r.lines = lines;
  r.pixels = pixels;
  r.frames = frames;
  r.turnaround = turnaround;
  s.raster = r;
  return Trajectory(s);
}

// Scans `t` with the fast axis measured at y(k) = r(k - delay) + err(k), the slow axis at
// slow(k, r_slow), the height of `surface` at the measured fast position; every frame the
// imager completes goes to `frames`.
std::vector<Frame> scan(const Trajectory& t, int delay, const std::function<double(std::uint64_t)>& err,
                        const std::function<double(std::uint64_t, double)>& slow, std::vector<LineMetrics>* lines = nullptr,
                        double band = 0.0) {
  ScanImager im(t, band);
  std::vector<Frame> frames;
  Point p, q;
  Events e;
  for (std::uint64_t k = 0; k < t.length(); ++k) {
    t.at(k, p, e);
    t.at(k >= static_cast<std::uint64_t>(delay) ? k - delay : 0, q, e);
    ScanSample s;
    s.k = k;
    s.r_fast = p.r[0];
    s.ym_fast = p.r[0];
    s.y_fast = q.r[0] + err(k);
    s.r_slow = p.r[1];
    s.y_slow = slow(k, p.r[1]);
    s.height = bumps(s.y_fast);
    if (im.add(s)) {
      if (lines) lines->push_back(im.line().m);
      if (im.frame_complete()) frames.push_back(im.frame());
    }
  }
  return frames;
}

const auto kNoErr = [](std::uint64_t) { return 0.0; };
const auto kSlowExact = [](std::uint64_t, double r) { return r; };

TEST(ScanImage, PerfectTrackingDrawsTheSurfaceInEveryImage) {
  const Trajectory t = raster(8, 128, 1);
  const auto frames = scan(t, 0, kNoErr, kSlowExact);
  ASSERT_EQ(frames.size(), 1u);
  const Frame& f = frames[0];
  EXPECT_EQ(f.lines.size(), 8u);
  for (int row = 0; row < 8; ++row)
    for (int p = 0; p < 128; ++p) {
      // The pixel's mean over its samples lies within the surface's range over the pixel.
      const double x = t.pixel_x_um(p), w = t.pixel_um();
      const double lo = std::min({bumps(x - w / 2), bumps(x + w / 2), bumps(x)}) - 5e-3;
      const double hi = std::max({bumps(x - w / 2), bumps(x + w / 2), bumps(x)}) + 5e-3;
      for (const Image* im : {&f.trace_cmd, &f.retrace_cmd, &f.trace_meas, &f.retrace_meas}) {
        ASSERT_TRUE(std::isfinite(im->at(row, p))) << "row " << row << " pixel " << p;
        EXPECT_GE(im->at(row, p), lo);
        EXPECT_LE(im->at(row, p), hi);
      }
      EXPECT_EQ(f.trace_cmd.at(row, p), f.trace_meas.at(row, p));
    }
  EXPECT_EQ(f.m.rms_err_um, 0.0);
  EXPECT_EQ(f.m.max_err_um, 0.0);
  EXPECT_NEAR(f.m.mismatch_px, 0.0, 1e-9);
  EXPECT_DOUBLE_EQ(f.m.usable_fraction, t.usable_fraction());
}

// A delay of d samples: during the trace the probe is v d h behind the command, so in the
// commanded image a feature appears v d h / w pixels to the right, on the retrace as much to
// the left: the retrace image lies 2 v d h / w pixels left of the trace image.
TEST(ScanImage, ADelayShiftsTraceAndRetraceApartByTwiceTheLag) {
  const Trajectory t = raster(4, 128, 1);
  const int d = 12;
  const double want = -2.0 * t.fast_velocity_um_s() * d / kFs / t.pixel_um();
  const auto frames = scan(t, d, kNoErr, kSlowExact);
  ASSERT_EQ(frames.size(), 1u);
  EXPECT_NEAR(frames[0].m.mismatch_px, want, 0.1) << "want " << want;
  EXPECT_LT(want, -3.0);  // a shift worth measuring
  // Placed where the probe was, the two agree again.
  EXPECT_NEAR(mismatch_px(frames[0].trace_meas, frames[0].retrace_meas), 0.0, 0.1);
  // The tracking error against y_m = r is the lag's: v d h on the linear part.
  EXPECT_NEAR(frames[0].m.max_err_um, t.fast_velocity_um_s() * d / kFs, 1e-9);
}

// The probe truly at x = r delayed by dc samples, its sensor reading y = x delayed by ds more,
// the height read at x (fractional delays: the trajectory interpolated between samples, exact
// on the linear part). Without timing the commanded images lie 2 v dc h / w apart and the
// measured ones 2 v ds h / w the other way; with the imager told both delays, both pairs
// coincide, and every line still completes (lag() samples after its end).
TEST(ScanImage, TheCommandAndSensorDelaysOnceToldLeaveTraceAndRetraceTogether) {
  const Trajectory t = raster(4, 128, 1);
  const double dc = 23.6, ds = 8.2;
  auto r_at = [&](double kk) {
    Point p, q;
    Events e;
    const double fl = std::floor(std::max(0.0, kk)), f = std::max(0.0, kk) - fl;
    t.at(static_cast<std::uint64_t>(fl), p, e);
    t.at(static_cast<std::uint64_t>(fl) + 1, q, e);
    return p.r[0] + f * (q.r[0] - p.r[0]);
  };
  std::vector<double> trace_x;  // the last line's measured x of its commanded pixels
  auto run = [&](const ImagerTiming& timing, std::uint64_t* lag) {
    ScanImager im(t, 0.0, timing);
    *lag = im.lag();
    std::vector<Frame> frames;
    Point p;
    Events e;
    for (std::uint64_t k = 0; k < t.length() + im.lag(); ++k) {
      t.at(k, p, e);
      const double kk = static_cast<double>(k);
      ScanSample s;
      s.k = k;
      s.r_fast = p.r[0];
      s.ym_fast = p.r[0];
      s.y_fast = r_at(kk - dc - ds);
      s.r_slow = s.y_slow = p.r[1];
      s.height = bumps(r_at(kk - dc));
      if (im.add(s)) {
        trace_x = im.line().trace_x;
        if (im.frame_complete()) frames.push_back(im.frame());
      }
    }
    return frames;
  };
  const double px = t.fast_velocity_um_s() / kFs / t.pixel_um();  // pixels per sample of delay
  std::uint64_t lag = 0;
  const auto raw = run({}, &lag);
  EXPECT_EQ(lag, 0u);
  ASSERT_EQ(raw.size(), 1u);
  EXPECT_NEAR(raw[0].m.mismatch_px, -2.0 * dc * px, 0.15);
  EXPECT_NEAR(raw[0].m.mismatch_measured_px, 2.0 * ds * px, 0.15);
  EXPECT_GT(2.0 * ds * px, 3.0);  // shifts worth measuring
  ASSERT_EQ(trace_x.size(), 128u);
  EXPECT_GT(std::abs(trace_x[64] - t.pixel_x_um(64)), 2.0 * t.pixel_um());  // untold: the sensor's lagging reading
  const auto told = run({dc, ds}, &lag);
  EXPECT_EQ(lag, static_cast<std::uint64_t>(std::ceil(dc + ds)) + 1);
  ASSERT_EQ(told.size(), 1u);
  EXPECT_EQ(told[0].lines.size(), 4u);
  EXPECT_NEAR(told[0].m.mismatch_px, 0.0, 0.05);
  EXPECT_NEAR(told[0].m.mismatch_measured_px, 0.0, 0.05);
  // A commanded pixel's measured position is where the probe was for it: within the pixel.
  ASSERT_EQ(trace_x.size(), 128u);
  for (int p = 0; p < 128; ++p) EXPECT_NEAR(trace_x[p], t.pixel_x_um(p), 0.5 * t.pixel_um()) << "pixel " << p;
  // A timing beyond its bounds is refused, naming it.
  try {
    ScanImager bad(t, 0.0, {std::nan(""), 0.0});
    ADD_FAILURE() << "a NaN delay was taken";
  } catch (const std::invalid_argument& e) {
    EXPECT_NE(std::string(e.what()).find("command_delay"), std::string::npos) << e.what();
  }
  EXPECT_THROW(ScanImager(t, 0.0, {0.0, 1e6}), std::invalid_argument);
}

TEST(ScanImage, AKnownErrorGivesItsRmsAndMaxInUmAndPercentOfTheRange) {
  const Trajectory t = raster(4, 64, 1);
  // +-0.01 um alternating: RMS 0.01, max 0.01 (and 0.03 outside the linear part, not counted).
  const auto err = [&](std::uint64_t k) { return t.linear(k) ? (k % 2 ? 0.01 : -0.01) : 0.03; };
  std::vector<LineMetrics> lines;
  const auto frames = scan(t, 0, err, kSlowExact, &lines);
  ASSERT_EQ(lines.size(), 4u);
  for (const LineMetrics& m : lines) {
    EXPECT_NEAR(m.rms_err_um, 0.01, 1e-12);
    EXPECT_NEAR(m.max_err_um, 0.01, 1e-12);
    EXPECT_NEAR(m.rms_err_pct, 100.0 * 0.01 / 6.0, 1e-10);
    EXPECT_GT(m.linear_samples, 0u);
  }
  EXPECT_NEAR(frames[0].m.rms_err_um, 0.01, 1e-12);
  EXPECT_NEAR(frames[0].m.max_err_pct, 100.0 * 0.01 / 6.0, 1e-10);
}

// The slow axis follows each step as 1 - exp(-t/T): its error step exp(-t/T) is within the
// band b from t = T ln(step/b) on (the moving average of kSettleWindow samples judges a few
// samples later). The first line has no step; a down frame's rows are reversed; a slow axis
// that never arrives is unsettled.
TEST(ScanImage, TheSlowStepSettlesAtItsExponentialTime) {
  const Trajectory t = raster(6, 64, 2);
  const double T = 0.0015, step = 6.0 / 6, h = 1.0 / kFs;
  const std::uint64_t L = t.samples_per_line(), k0 = t.lead_in();
  const auto slow = [&](std::uint64_t k, double r) {
    if (k < k0) return r;
    const std::uint64_t i = (k - k0) % L;
    Point p;
    Events e;
    t.at(k - i > 0 ? k - i - 1 : 0, p, e);  // where it was before this line's step
    return r + (p.r[1] - r) * std::exp(-static_cast<double>(i) * h / T);
  };
  std::vector<LineMetrics> lines;
  const auto frames = scan(t, 0, kNoErr, slow, &lines);
  ASSERT_EQ(lines.size(), 12u);
  ASSERT_EQ(frames.size(), 2u);
  EXPECT_TRUE(std::isnan(lines[0].settle_s)) << "the first line has no step";
  EXPECT_TRUE(std::isnan(lines[6].settle_s)) << "no step between the frames (rows 5, 5)";
  const double want = T * std::log(step / (0.1 * step));
  for (std::size_t n : {1u, 2u, 5u, 7u, 11u}) {
    EXPECT_TRUE(lines[n].settled) << n;
    EXPECT_GE(lines[n].settle_s, want - 2 * h) << n;
    EXPECT_LE(lines[n].settle_s, want + (kSettleWindow / 2 + 2) * h) << n;
  }
  EXPECT_EQ(lines[7].row, 4u);  // frame 2 runs back down
  EXPECT_EQ(frames[1].lines.front().row, 5u);
  EXPECT_EQ(frames[0].m.unsettled, 0u);
  EXPECT_NEAR(frames[0].m.settle_max_s, lines[1].settle_s, 3 * h);
  // Never arriving: half the step off for good.
  const auto stuck = [&](std::uint64_t k, double r) { return k < k0 + L ? r : r + 0.5; };
  std::vector<LineMetrics> bad;
  (void)scan(t, 0, kNoErr, stuck, &bad);
  EXPECT_FALSE(bad[1].settled);
  EXPECT_TRUE(std::isnan(bad[1].settle_s));
}

// A grating correlates as well at one period more or less: the mismatch is the lag nearest 0
// (here 3 px, not 3 - 20 or 3 + 20), sub-pixel as for any image.
TEST(ScanImage, APeriodicSampleGivesTheMismatchBelowHalfItsPeriod) {
  for (const double shift : {3.0, -4.5, 8.25}) {
    Image a, b;
    a.pixels = b.pixels = 128;
    a.lines = b.lines = 4;
    a.v.resize(512);
    b.v.resize(512);
    for (int r = 0; r < 4; ++r)
      for (int p = 0; p < 128; ++p) {
        // A smooth, rounded grating of period 20 px (and a tilt the rows' centring keeps).
        const auto g = [&](double x) { return std::tanh(3.0 * std::sin(2.0 * M_PI * x / 20.0)) + 0.002 * x; };
        a.at(r, p) = g(p);
        b.at(r, p) = g(p - shift);
      }
    EXPECT_NEAR(mismatch_px(a, b), shift, 0.15) << "shift " << shift;
  }
}

TEST(ScanImage, AFeaturelessFrameHasNoMismatchAndANonRasterIsRefused) {
  Image flat;
  flat.pixels = 32;
  flat.lines = 2;
  flat.v.assign(64, 1.0);
  EXPECT_TRUE(std::isnan(mismatch_px(flat, flat)));
  TrajectorySpec s;
  s.fs = kFs;
  const Trajectory no_raster(s);
  EXPECT_THROW(ScanImager im(no_raster), std::invalid_argument);
}

}  // namespace
}  // namespace nanomrac::scan
