#pragma once
// An offline raster scan on the twin of a stage of several axes (issue 22): every axis runs
// sim::run's per-sample rules (axis_run.hpp: the loop's run core, the estimator service's
// RunEstimator, the loop's theta_c gate), all in one tick on one sample clock, as one RT loop
// owns a multi-channel DAQ:
//   the stage sampled at one instant (every ADC channel and the height channel);
//   each axis: u_k = its core's law on its ADC sample and its trajectory reference; its DAC;
//   each axis's estimator and theta_c; a fatal step or a guard trip on any axis ends the scan
//   for every axis (the services: every DAC to its safe output), naming the axis.
// The images and their figures of merit are scan/image.hpp's, from the fast and slow axes'
// samples and the height channel. Pure: no I/O.
#include <array>
#include <cstdint>
#include <functional>
#include <string>
#include <vector>

#include "loop/tracking.hpp"
#include "scan/image.hpp"
#include "scan/trajectory.hpp"
#include "sim/experiment.hpp"
#include "twin/stage.hpp"

namespace nanomrac::sim {

struct ScanConfig {
  std::vector<SimConfig> axes;      // each axis's run: design, estimator, theta schedule, guard, its twin
  twin::StageParams stage;          // coupling and surface (each axis's twin comes from axes[a])
  scan::TrajectorySpec trajectory;  // a raster (frames > 0) on two of the axes, or waveforms that end (a move)
  /// The imager told the fast axis's designed delays (imager_timing); false: every sample's
  /// own positions (what an uncompensated pixel clock gives).
  bool delay_compensation = true;
  /// Time the stage is run past the trajectory's end, holding its last point (s; a move's
  /// settling is seen there).
  double hold_after_s = 0.0;
};
/// The imager's timing for a fast axis run with this design (scan/image.hpp): the true
/// position behind r by Wm's DC group delay and half a sample (the loop holds r over each
/// sample as it integrates Wm) less Wa's (y = y_m on the linear part), the sensor behind the
/// true position by Wa's; in samples at the design's fs (the paper's: 24.1 and 8.2).
scan::ImagerTiming imager_timing(const control::DesignSpec& spec);
/// Throws std::invalid_argument naming the bad value. continuous: a raster of frames 0 (until
/// stopped) is taken (the services'; an offline scan needs an end).
void validate(const ScanConfig& c, bool continuous = false);

/// The scan of a run whose experiment is a raster (loop::RunSpec: reference raster, its line
/// rate fr_hz, fast range 2 amplitude_um, lines, pixels, frames, turnaround, slow range and
/// mode): stage_scan of `x` and that raster — what `mrac scan` and mrac-loop both run; a move
/// (reference move: axis_move of its axis, distance, bounds or step, and hold) — what `mrac move`
/// and mrac-loop run; or a table run (axis_waves of x.tables' points by table_x, _y, _z). Throws
/// std::invalid_argument for any other run, and for an axis the stage lacks (x.stage.axes).
ScanConfig scan_config(const SimConfig& x);

/// The scan of the stage (docs/scanning.md) of x.stage.axes axes (the configuration's
/// stage.axes, 2 or 3): x the run of `x` (the paper's stage), y and z the axes of x.stage (the
/// configuration's stage section; default twin::two_axis_stage(): y a slower axis, z the paper's
/// plant), each with its design on its own model (its Table I form as the initial estimate, no
/// harmonic feedforward), x.stage's coupling and sample, and raster `r` on axes 0, 1 (z holding
/// at 0). Throws std::invalid_argument for stage.axes outside [2, 3].
ScanConfig stage_scan(const SimConfig& x, const scan::RasterSpec& r);

/// The same stage (stage_scan's axes, coupling and surface) on a waveform per axis (x, y, z:
/// scan::AxisWave: hold, move, sine or table; each axis's pre-filter W2 on its sine's frequency
/// or its repeated table's period), then `hold_s` held after the last one ends. A waveform on an
/// axis the stage lacks (z on a stage of 2) is refused.
ScanConfig axis_waves(const SimConfig& x, const std::array<scan::AxisWave, scan::kMaxAxes>& waves, double hold_s);

/// A point-to-point move of `axis` of the same stage (stage_scan's axes, coupling and surface),
/// from 0 by `distance` um under `limits` (scan::Move; kStepLimits: a step, the profile over
/// within a sample), the other axes holding at 0, then `hold_s` held.
ScanConfig axis_move(const SimConfig& x, int axis, double distance, const scan::MoveLimits& limits, double hold_s);
inline constexpr scan::MoveLimits kStepLimits{1e12, 1e18, 1e24};

/// How far the loop's own reference model draws a raster's fast axis from the raster: y_m =
/// Wm r integrated as the loop does it (loop/closed_loop.hpp: BS3, r held over each sample)
/// from the trajectory's start, against r on the linear part of the third line (steady state;
/// y_m read imager_timing's delay later, as the images pair them): the RMS in % of the fast
/// range. The MRC makes y follow y_m, so this is a floor on the image's distortion that no
/// adaptation or feedforward removes (0.036 % at 50 Hz, 0.32 % at 100 Hz, 1.21 % at 200 Hz
/// for the paper's design and a turnaround of 0.1).
double reference_model_error_pct(const scan::Trajectory& t, int fast_axis, const control::DesignSpec& spec);
/// The bound validate() holds a raster's line rate to: the fast-axis error, 1 %.
inline constexpr double kMaxReferenceModelErrorPct = 1.0;

/// What a scan runs, derived once for sim::scan and for mrac-loop's raster runs: each axis's run
/// (its experiment lasting the trajectory, validated), its core's configuration (on its
/// trajectory axis, `t`, which must outlive the cores), the stage's twin (each axis's twin from
/// its run: its own dynamics, no payload change), the imager's timing, and how many samples
/// the scan has (the trajectory, the imager's lag and the hold after it).
struct ScanPlan {
  std::vector<SimConfig> runs;
  std::vector<loop::CoreConfig> cores;
  twin::StageParams stage;
  scan::ImagerTiming timing;
  std::uint64_t samples = 0;
};
/// Validates `c` (throws std::invalid_argument naming the value); `t` is Trajectory(c.trajectory).
/// continuous: as validate's (samples is then 0: until stopped).
ScanPlan plan_scan(const ScanConfig& c, const scan::Trajectory& t, loop::ApplyPolicy policy = loop::ApplyPolicy::kAtValidFrom,
                   bool continuous = false);

/// The imager's sample of one tick: the fast and slow axes' loop samples and the height
/// channel (sim::scan and mrac-loop's publisher image the same way).
inline scan::ScanSample scan_sample(std::uint64_t k, const loop::LoopSample& fast, const loop::LoopSample& slow,
                                    double height) noexcept {
  scan::ScanSample ss;
  ss.k = k;
  ss.r_fast = fast.r;
  ss.y_fast = fast.y;
  ss.ym_fast = fast.ym;
  ss.r_slow = slow.r;
  ss.y_slow = slow.y;
  ss.height = height;
  return ss;
}

struct AxisSummary {
  loop::TrackingStats tracking;  // the whole scan, e = y - y_m
  control::PlantParameters final_estimate;
  std::uint64_t theta_applied = 0, refusals = 0;
};

struct ScanResult {
  std::vector<scan::Frame> frames;
  std::vector<scan::LineMetrics> lines;
  std::vector<AxisSummary> axes;
  std::uint64_t samples = 0;
  bool diverged = false;
  std::string diverged_what;
  double diverged_at_s = 0.0;
};

/// Runs the scan; on_line (optional) is told of every completed line, on_sample (optional) of
/// every sample (k and each axis's loop sample, axes in order).
ScanResult scan(const ScanConfig& c, const std::function<void(const scan::LineMetrics&)>& on_line = {},
                const std::function<void(std::uint64_t, const loop::LoopSample*)>& on_sample = {});

}  // namespace nanomrac::sim
