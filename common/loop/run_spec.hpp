#pragma once
// A run's specification: what the stage is asked to do from k = 0 until it ends. Shared
// by the offline experiments (mrac sim), the loop service (a start-run command) and the
// estimator and plant services, which re-initialise for every run.
//
// Presets (Section V-B): payload-step (Fig. 10: no payload, 50 Hz triangle of 3 um,
// payload added at 5 s, 10 s), stationary-1/2/3 (Table III: no payload 3 um; payload
// 3 um; payload 6 um). Units: um, Hz, s. Pure (no I/O).

#include <cstdint>
#include <limits>
#include <optional>
#include <string>

#include "control/plant_model.hpp"
#include "ident/excitation.hpp"
#include "scan/trajectory.hpp"

namespace nanomrac::loop {

enum class ReferenceKind { kTriangle, kSine, kRaster, kMove, kTable, kExcitation };
/// An axis of the two-axis stage, by name (a move's).
enum class StageAxis { kX, kY, kZ };
const char* to_string(StageAxis a) noexcept;
/// How the loop is clocked: realtime (absolute-deadline timer), lockstep (paced by the DAQ,
/// theta_c applied exactly at valid_from), freerun (as fast as possible).
enum class Clock { kRealtime, kLockstep, kFreerun };
const char* to_string(ReferenceKind k) noexcept;
/// triangle | sine | raster | move | table | excitation; throws std::invalid_argument naming the allowed values.
ReferenceKind parse_reference_kind(const std::string& s);

struct RunSpec {
  std::string name = "payload-step";   // the preset it came from, or "custom"
  ReferenceKind reference = ReferenceKind::kTriangle;
  double amplitude_um = 3.0;
  double fr_hz = 50.0;                  // reference frequency (also W2's centre, eq. 11)
  double duration_s = 10.0;             // 0: until stopped (services only)
  bool payload_at_start = false;        // twin: payload on from k = 0
  double change_time_s = 5.0;           // twin: payload added at this time (inf: never)
  bool adapt = true;                    // false: adaptation frozen at the initial estimate
  double initial_estimate_scale = 1.0;  // theta_hat(0) = scale x Table I without payload
  std::optional<control::PlantParameters> initial_estimate;  // overrides the scale
  std::optional<Clock> clock;           // services: nullopt = the loop's configured clock
  // A raster scan of the two-axis stage (reference raster; docs/scanning.md): fr_hz is its line
  // rate and 2 amplitude_um its fast range; its length is the scan's (duration_s unused).
  int lines = 256;                      // rows per frame
  int pixels = 256;                     // pixels per trace (<= kMaxLinePixels through the services)
  int frames = 1;                       // 0: continuous (services only)
  double turnaround = 0.1;              // fraction of each half-line spent turning
  double slow_range_um = 6.0;
  scan::SlowMode slow = scan::SlowMode::kStaircase;
  // A point-to-point move of one axis of the two-axis stage (reference move; sim::axis_move,
  // docs/scanning.md): from 0 by distance_um under the jerk-limited profile's bounds (or a step),
  // the other axis holding at 0, then hold_s held; the summary gives its settling to
  // +-settle_band_pct % of the distance. Its length is the move's (duration_s unused).
  StageAxis move_axis = StageAxis::kX;
  double distance_um = 1.0;
  double velocity_um_s = 1000.0;        // the profile's bounds (scan::MoveLimits)
  double acceleration_um_s2 = 1.0e6;
  double jerk_um_s3 = 1.0e9;
  bool step = false;                    // a step: the profile over within a sample (the bounds unused)
  double hold_s = 0.03;                 // a move's (and a table run's) hold after its end
  double settle_band_pct = 1.0;
  // Uploaded waveform tables on the two-axis stage (reference table; sim::axis_waves): each
  // axis's table by its id (scan::table_id of its points: the gateway's UploadWaveform; 0: the
  // axis holds at 0), one point every table_divider samples, played table_repeats times (0:
  // until stopped, services only), held or interpolated, then hold_s held.
  std::uint64_t table_x = 0, table_y = 0, table_z = 0;  // table_z: a stage of 3 axes only
  int table_divider = 1;
  int table_repeats = 1;
  bool table_interpolate = false;
  // An identification run (reference excitation; ident/excitation.hpp, docs/ident.md): the
  // excitation from k = 0, in open loop the DAC's u itself (V, within the guard's position and
  // saturation bounds), else the reference r (um) of the loop; its length is the excitation's
  // (duration_s unused); the twin's payload does not change in it (payload_at_start chooses).
  ident::ExcitationSpec excitation{ident::ExcitationKind::kMultisine, 2.0, 0.0, 20.0, 2000.0, 40000.0, 8192, 16, 1, 60, 40, 0.1, 1};
  bool open_loop = true;

  [[nodiscard]] bool raster() const noexcept { return reference == ReferenceKind::kRaster; }
  [[nodiscard]] bool move() const noexcept { return reference == ReferenceKind::kMove; }
  /// A run of the two-axis stage on a trajectory (sim::scan_config): a raster or a move.
  [[nodiscard]] bool table() const noexcept { return reference == ReferenceKind::kTable; }
  [[nodiscard]] bool staged() const noexcept { return raster() || move() || table(); }
  [[nodiscard]] bool identification() const noexcept { return reference == ReferenceKind::kExcitation; }
  [[nodiscard]] bool unlimited() const noexcept {
    return raster() ? frames == 0 : move() || identification() ? false : table() ? table_repeats == 0 : duration_s == 0.0;
  }
  /// The stage's axes the run drives: a staged run (a raster, a move, a table run) every axis of
  /// the stage (the configuration's stage.axes, 2 or 3), any other run axis x alone.
  [[nodiscard]] int axes(int stage_axes) const noexcept { return staged() ? stage_axes : 1; }
  /// Samples in the run at fs (0 when unlimited; a raster's or a move's are its scan's: sim::scan_config;
  /// an identification run's its excitation's at fs).
  [[nodiscard]] std::uint64_t samples(double fs) const noexcept;
};

/// payload-step | stationary-1 | stationary-2 | stationary-3; throws std::invalid_argument.
RunSpec preset(const std::string& name);

/// Pixels per line a raster through the services may have (the ScanLine message's rows).
inline constexpr int kMaxLinePixels = 1024;

/// Throws std::invalid_argument naming the bad value and its range. allow_unlimited:
/// duration 0 (until stopped) is accepted (the services; not an offline run).
void validate(const RunSpec& s, bool allow_unlimited = false);

/// A payload change asked for explicitly (mrac sim --change-time, the YAML's
/// experiment.change_time_s, a start-run request's change_time_s) must happen during the
/// run: change_time in [0, duration) for a run of limited duration (any time for one
/// until stopped). A preset's own change time in a shorter run is not checked: that run
/// simply has no change. Throws std::invalid_argument naming both values.
void validate_change_time(const RunSpec& s);

/// theta_hat(0) of a run.
control::PlantParameters initial_estimate(const RunSpec& s);

/// Triangle wave of amplitude a (um), zero mean, starting at 0 rising.
double triangle(double t, double amplitude, double f) noexcept;
/// A staged run's axes against the stage's (stage.axes: 2 or 3): a move of an axis the stage
/// lacks, or a table on one, is refused naming the key and the stage's axes. Throws
/// std::invalid_argument.
void validate_axes(const RunSpec& s, int stage_axes);

/// The run's reference r(t) (um). RT-safe.
double reference(const RunSpec& s, double t) noexcept;

}  // namespace nanomrac::loop
