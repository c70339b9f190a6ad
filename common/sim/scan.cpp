#include "sim/scan.hpp"

#include <cmath>
#include <numbers>
#include <limits>
#include <memory>
#include <optional>
#include <stdexcept>

#include <Eigen/QR>

#include "control/linear_bs3.hpp"
#include "control/state_space.hpp"
#include "loop/stage_daq.hpp"
#include "sim/axis_run.hpp"

namespace nanomrac::sim {

namespace {

constexpr std::uint64_t kScanRunId = 1;

const char* axis_name(int a) { return a == 0 ? "x" : a == 1 ? "y" : "z"; }

}  // namespace

void validate(const ScanConfig& c, bool continuous) {
  const int n = static_cast<int>(c.axes.size());
  if (n < 1 || n > scan::kMaxAxes)
    throw std::invalid_argument("scan: " + std::to_string(n) + " axes, out of range [1, " + std::to_string(scan::kMaxAxes) + "]");
  if (c.trajectory.axes != n)
    throw std::invalid_argument("scan: the trajectory has " + std::to_string(c.trajectory.axes) + " axes, the stage " +
                                std::to_string(n));
  if (!c.trajectory.raster) {
    // The trajectory's own checks (travel, bounds, a table's size) run here either way.
    if (scan::Trajectory(c.trajectory).length() == 0 && !continuous)
      throw std::invalid_argument("scan: the trajectory is continuous (a sine or table of 0 cycles/repeats): an offline run needs an end");
  } else if (c.trajectory.raster->frames < (continuous ? 0 : 1))
    throw std::invalid_argument("scan: raster.frames = " + std::to_string(c.trajectory.raster->frames) +
                                ": an offline scan needs a number of frames (0, continuous, has no end)");
  if (!(c.hold_after_s >= 0.0 && c.hold_after_s <= 60.0))
    throw std::invalid_argument("scan: hold_after_s = " + std::to_string(c.hold_after_s) + " s, out of range [0, 60]");
  for (int a = 0; a < n; ++a)
    if (c.axes[a].estimator.spec.fs != c.trajectory.fs)
      throw std::invalid_argument(std::string("scan: axis ") + axis_name(a) + " runs at fs = " +
                                  std::to_string(c.axes[a].estimator.spec.fs) + " Hz, the trajectory at " +
                                  std::to_string(c.trajectory.fs) + " Hz");
  if (c.trajectory.raster) {
    // A line rate the loop cannot follow: its reference model alone draws the raster further
    // off than the bound (the MRC follows y_m, not r).
    const scan::RasterSpec& r = *c.trajectory.raster;
    const control::DesignSpec& spec = c.axes[r.fast_axis].estimator.spec;
    const double e = reference_model_error_pct(scan::Trajectory(c.trajectory), r.fast_axis, spec);
    if (e > kMaxReferenceModelErrorPct)
      throw std::invalid_argument(
          "raster.line_rate_hz = " + control::format_number(r.line_rate_hz) + ": the loop cannot follow it: its reference model (Wm, " +
          control::format_number(spec.omega_m / (2.0 * std::numbers::pi)) + " Hz) alone draws the fast axis's linear part " +
          control::format_number(std::round(e * 100.0) / 100.0) + " % of the range (RMS) off the raster, beyond " +
          control::format_number(kMaxReferenceModelErrorPct) + " %: lower the line rate, widen the turnaround (raster.turnaround = " +
          control::format_number(r.turnaround) + ") or raise the reference model's bandwidth (design.fm)");
  }
}

scan::ImagerTiming imager_timing(const control::DesignSpec& spec) {
  const double wm = control::reference_model(spec).Wm().dc_group_delay();
  const double wa = control::filter_tf(spec.omega_c, spec.omega_n()).dc_group_delay();
  // The loop integrates Wm with r held over each sample (loop/closed_loop.hpp): behind a ramp
  // the held r is r half a sample earlier, so y_m lags r by Wm's delay and h/2.
  return scan::ImagerTiming{(wm - wa) * spec.fs + 0.5, wa * spec.fs};
}

double reference_model_error_pct(const scan::Trajectory& t, int fast_axis, const control::DesignSpec& spec) {
  const control::StateSpace wm = control::realize(control::reference_model(spec).Wm());
  const control::LinearBs3 step(wm.A, wm.B, 1.0 / spec.fs);
  const Eigen::RowVectorXd c = wm.C.row(0);
  const double d = imager_timing(spec).command_delay + imager_timing(spec).sensor_delay;  // y_m behind r
  const std::uint64_t L = t.samples_per_line(), k0 = t.lead_in() + 2 * L;
  const std::uint64_t end = k0 + L + static_cast<std::uint64_t>(std::ceil(d)) + 2;
  Eigen::VectorXd x = Eigen::VectorXd::Zero(wm.order());
  // From rest where the trajectory starts (the DC state of r(0): Wm's gain is 1).
  const double r0 = t.reference(0, fast_axis);
  x = -wm.A.colPivHouseholderQr().solve(wm.B.col(0) * r0);
  std::vector<double> ym(end);
  for (std::uint64_t k = 0; k < end; ++k) {
    ym[k] = c.dot(x);
    const double r = t.reference(k, fast_axis);
    step.step(x, &r);
  }
  double e2 = 0.0;
  std::uint64_t n = 0;
  for (std::uint64_t k = k0; k < k0 + L; ++k) {
    if (!t.linear(k)) continue;
    const double kk = static_cast<double>(k) + d, fl = std::floor(kk);
    const auto i = static_cast<std::uint64_t>(fl);
    const double y = ym[i] + (kk - fl) * (ym[i + 1] - ym[i]);
    const double e = y - t.reference(k, fast_axis);
    e2 += e * e;
    ++n;
  }
  return n ? 100.0 * std::sqrt(e2 / static_cast<double>(n)) / t.spec().raster->fast_range_um : 0.0;
}

ScanConfig scan_config(const SimConfig& x) {
  const loop::RunSpec& s = x.experiment;
  loop::validate_axes(s, x.stage.axes);
  if (s.move()) {
    return axis_move(x, static_cast<int>(s.move_axis), s.distance_um,
                     s.step ? kStepLimits : scan::MoveLimits{s.velocity_um_s, s.acceleration_um_s2, s.jerk_um_s3}, s.hold_s);
  }
  if (s.table()) {
    std::array<scan::AxisWave, scan::kMaxAxes> w{};
    const std::uint64_t ids[scan::kMaxAxes] = {s.table_x, s.table_y, s.table_z};
    for (int a = 0; a < scan::kMaxAxes; ++a) {
      if (ids[a] == 0) continue;
      const auto it = x.tables.find(ids[a]);
      if (it == x.tables.end() || !it->second)
        throw std::invalid_argument(std::string("experiment.table_") + axis_name(a) + " = " + std::to_string(ids[a]) +
                                    ": no waveform of that id has been uploaded (UploadWaveform)");
      w[a].kind = scan::WaveKind::kTable;
      w[a].table.points_um = *it->second;
      w[a].table.divider = static_cast<std::uint32_t>(s.table_divider);
      w[a].table.repeats = static_cast<std::uint32_t>(s.table_repeats);
      w[a].table.interpolate = s.table_interpolate;
    }
    return axis_waves(x, w, s.hold_s);
  }
  if (!s.raster())
    throw std::invalid_argument(std::string("experiment.reference = ") + loop::to_string(s.reference) +
                                ": not a run of the stage (raster, move, table)");
  scan::RasterSpec r;
  r.line_rate_hz = s.fr_hz;
  r.fast_range_um = 2.0 * s.amplitude_um;
  r.slow_range_um = s.slow_range_um;
  r.lines = s.lines;
  r.pixels = s.pixels;
  r.frames = s.frames;
  r.turnaround = s.turnaround;
  r.slow = s.slow;
  return stage_scan(x, r);
}

ScanConfig stage_scan(const SimConfig& x, const scan::RasterSpec& r) {
  const int n = x.stage.axes;
  if (n < 2 || n > scan::kMaxAxes)
    throw std::invalid_argument("stage.axes = " + std::to_string(n) + " is out of range [2, " + std::to_string(scan::kMaxAxes) + "]");
  ScanConfig c;
  c.stage = x.stage;
  c.axes.assign(static_cast<std::size_t>(n), x);
  for (int a = 1; a < n; ++a) {  // y and z: the stage section's plants, each its design on its own model
    SimConfig& o = c.axes[a];
    o.twin.before = c.stage.axis[a].before;
    o.twin.after = c.stage.axis[a].before;  // a scan changes no payload (the axis's plant is the stage section's)
    o.twin.seed = c.stage.axis[a].seed;
    o.experiment.initial_estimate = c.stage.axis[a].before;
    o.harmonics = 0;  // the harmonic feedforward is the fast axis's (periodic at the line rate)
  }
  for (SimConfig& a : c.axes) {
    a.experiment.payload_at_start = false;
    a.experiment.change_time_s = std::numeric_limits<double>::infinity();
    a.experiment.fr_hz = r.line_rate_hz;  // the pre-filter's W2 and the feedforward on the line rate
  }
  c.trajectory.fs = x.estimator.spec.fs;
  c.trajectory.axes = n;
  c.trajectory.raster = r;  // on axes 0, 1; z (a stage of 3 axes) holds at 0
  for (int a = 0; a < n; ++a)
    c.trajectory.travel[a] = scan::Travel{-c.axes[a].guard.max_position_um, c.axes[a].guard.max_position_um};
  return c;
}

ScanConfig axis_waves(const SimConfig& x, const std::array<scan::AxisWave, scan::kMaxAxes>& waves, double hold_s) {
  ScanConfig c = stage_scan(x, scan::RasterSpec{});
  c.trajectory.raster.reset();
  const int n = c.trajectory.axes;
  for (int a = 0; a < scan::kMaxAxes; ++a) {
    const scan::AxisWave& w = waves[a];
    if (a >= n) {
      if (w.kind != scan::WaveKind::kHold || w.hold_um != 0.0)
        throw std::invalid_argument(std::string("axis ") + axis_name(a) + ": a waveform on a stage of " + std::to_string(n) +
                                    " axes (stage.axes = " + std::to_string(n) + ")");
      continue;
    }
    c.trajectory.waves[a] = w;
    // The pre-filter's W2 (eq. 11) on the waveform's fundamental where W2 can sit there (a
    // sine's frequency; a repeated table's period: above W2's half width, within fr_hz's range),
    // else at the default line rate's (50 Hz).
    double f = 0.0;
    if (w.kind == scan::WaveKind::kSine) f = w.sine.frequency_hz;
    if (w.kind == scan::WaveKind::kTable && !w.table.points_um.empty())
      f = c.trajectory.fs / (static_cast<double>(w.table.divider) * static_cast<double>(w.table.points_um.size()));
    if (f > x.estimator.prefilter.w2_half_width_hz && f <= 1000.0) c.axes[a].experiment.fr_hz = f;
  }
  c.hold_after_s = hold_s;
  validate(c, /*continuous=*/true);  // sim::scan refuses a continuous one (offline needs an end)
  return c;
}

ScanConfig axis_move(const SimConfig& x, int axis, double distance, const scan::MoveLimits& limits, double hold_s) {
  if (axis < 0 || axis >= x.stage.axes)
    throw std::invalid_argument("move: axis " + std::to_string(axis) + ", out of range [0, " + std::to_string(x.stage.axes - 1) +
                                "] (" + (x.stage.axes == 3 ? "x, y, z" : "x, y") + ")");
  std::array<scan::AxisWave, scan::kMaxAxes> w{};
  w[axis].kind = scan::WaveKind::kMove;
  w[axis].hold_um = distance;
  w[axis].limits = limits;
  return axis_waves(x, w, hold_s);
}

ScanPlan plan_scan(const ScanConfig& cfg, const scan::Trajectory& traj, loop::ApplyPolicy policy, bool continuous) {
  validate(cfg, continuous);
  ScanPlan p;
  const int n_axes = static_cast<int>(cfg.axes.size());
  const std::uint64_t n = traj.length();
  const double h = 1.0 / cfg.trajectory.fs;
  // Each axis's run: its twin (twin_params of its own run), its core on its trajectory axis.
  p.stage = cfg.stage;
  p.stage.axes = n_axes;
  p.runs = cfg.axes;
  for (int a = 0; a < n_axes; ++a) {
    p.runs[a].experiment.duration_s = static_cast<double>(n) * h;
    validate(p.runs[a]);
    p.stage.axis[a] = twin_params(p.runs[a]);
    // A stage's axes have dynamics of their own (the run's twin; Table I is axis x's), and a
    // scan changes no payload.
    p.stage.axis[a].before = p.runs[a].twin.before;
    p.stage.axis[a].after = p.runs[a].twin.after;
    p.stage.axis[a].change_time_s = std::numeric_limits<double>::infinity();
    loop::CoreConfig core = core_config(p.runs[a], policy);
    core.trajectory = &traj;
    core.axis = a;
    p.cores.push_back(core);
  }
  std::uint64_t lag = 0;
  if (cfg.trajectory.raster) {
    if (cfg.delay_compensation) p.timing = imager_timing(cfg.axes[cfg.trajectory.raster->fast_axis].estimator.spec);
    lag = scan::ScanImager::lag_of(p.timing);
  }
  // The imager works lag() samples behind: the stage holds at the trajectory's end for them.
  p.samples = n == 0 ? 0 : n + lag + static_cast<std::uint64_t>(std::llround(cfg.hold_after_s * cfg.trajectory.fs));
  return p;
}

ScanResult scan(const ScanConfig& cfg, const std::function<void(const scan::LineMetrics&)>& on_line,
                const std::function<void(std::uint64_t, const loop::LoopSample*)>& on_sample) {
  validate(cfg);
  const scan::Trajectory traj(cfg.trajectory);
  const ScanPlan plan = plan_scan(cfg, traj);
  const int n_axes = static_cast<int>(cfg.axes.size());
  const double h = 1.0 / cfg.trajectory.fs;
  std::vector<std::unique_ptr<AxisRun>> axes;
  for (int a = 0; a < n_axes; ++a) axes.push_back(std::make_unique<AxisRun>(plan.runs[a], plan.cores[a], kScanRunId));
  loop::StageDaq stage(plan.stage);
  // Images of a raster only (a move, sine or table is a run of its samples).
  const bool raster = cfg.trajectory.raster.has_value();
  const int fast = raster ? cfg.trajectory.raster->fast_axis : 0, slow = raster ? cfg.trajectory.raster->slow_axis : 0;
  std::optional<scan::ScanImager> imager;
  if (raster) imager.emplace(traj, 0.0, plan.timing);
  const std::uint64_t total = plan.samples;
  std::vector<loop::TrackingMetrics> metrics(n_axes);
  ScanResult res;
  loop::LoopSample s[scan::kMaxAxes];
  for (std::uint64_t k = 0; k < total; ++k) {
    bool stop = false;
    for (int a = 0; a < n_axes && !stop; ++a) {
      const AxisRun::Out o = axes[a]->step(stage.channel(a), k, s[a]);
      if (!o.sampled || o.step == loop::RunCore::Step::kGuard) {
        // One axis's fault ends the scan for every axis (the services: every DAC safe).
        res.diverged = true;
        res.diverged_what = std::string("axis ") + axis_name(a) + ": loop: " + axes[a]->core.describe(o.step, k);
        res.diverged_at_s = static_cast<double>(k) * h;
        stop = true;
      } else if (o.st.restarted && !res.diverged) {
        res.diverged = true;
        res.diverged_what = std::string("axis ") + axis_name(a) + ": estimator: " + estimation::describe_restart(o.st, k);
        res.diverged_at_s = static_cast<double>(k) * h;
      }
    }
    if (stop) break;
    for (int a = 0; a < n_axes; ++a) metrics[a].add(k, s[a].r, s[a].ym, s[a].y);
    if (on_sample) on_sample(k, s);
    res.samples = k + 1;
    if (!imager) continue;
    if (imager->add(scan_sample(k, s[fast], s[slow], stage.height()))) {
      res.lines.push_back(imager->line().m);
      if (on_line) on_line(imager->line().m);
      if (imager->frame_complete()) res.frames.push_back(imager->frame());
    }
  }
  for (int a = 0; a < n_axes; ++a) {
    AxisSummary sum;
    sum.tracking = metrics[a].whole_run();
    sum.final_estimate = axes[a]->est.estimator().estimate();
    sum.theta_applied = axes[a]->core.core().theta_applied();
    sum.refusals = axes[a]->est.estimator().refusals() + axes[a]->gate_refusals;
    res.axes.push_back(sum);
  }
  return res;
}

}  // namespace nanomrac::sim
