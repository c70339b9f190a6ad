#include "loop/run_spec.hpp"

#include "control/mrc_design.hpp"

#include <cmath>
#include <stdexcept>

namespace nanomrac::loop {

const char* to_string(ReferenceKind k) noexcept {
  switch (k) {
    case ReferenceKind::kSine: return "sine";
    case ReferenceKind::kRaster: return "raster";
    case ReferenceKind::kMove: return "move";
    case ReferenceKind::kTable: return "table";
    case ReferenceKind::kExcitation: return "excitation";
    case ReferenceKind::kTriangle: break;
  }
  return "triangle";
}

const char* to_string(StageAxis a) noexcept { return a == StageAxis::kZ ? "z" : a == StageAxis::kY ? "y" : "x"; }

ReferenceKind parse_reference_kind(const std::string& s) {
  if (s == "triangle") return ReferenceKind::kTriangle;
  if (s == "sine") return ReferenceKind::kSine;
  if (s == "raster") return ReferenceKind::kRaster;
  if (s == "move") return ReferenceKind::kMove;
  if (s == "table") return ReferenceKind::kTable;
  if (s == "excitation") return ReferenceKind::kExcitation;
  throw std::invalid_argument("reference = '" + s + "' is unknown (allowed: triangle, sine, raster, move, table, excitation)");
}

std::uint64_t RunSpec::samples(double fs) const noexcept {
  if (identification()) {
    ident::ExcitationSpec x = excitation;
    x.fs = fs;
    try {
      return ident::excitation_length(x);
    } catch (const std::invalid_argument&) {
      return 0;  // validate() names what is wrong
    }
  }
  return unlimited() || staged() ? 0 : static_cast<std::uint64_t>(std::llround(duration_s * fs));
}

RunSpec preset(const std::string& name) {
  const double inf = std::numeric_limits<double>::infinity();
  RunSpec s;
  s.name = name;
  if (name == "payload-step") return s;
  s.change_time_s = inf;
  if (name == "stationary-1") return s;
  s.payload_at_start = true;
  if (name == "stationary-2") return s;
  s.amplitude_um = 6.0;
  if (name == "stationary-3") return s;
  throw std::invalid_argument("experiment '" + name +
                              "' is unknown (allowed: payload-step, stationary-1, stationary-2, stationary-3)");
}

void validate(const RunSpec& s, bool allow_unlimited) {
  if (s.raster()) {
    // The raster's own checks (its line rate against fs, its travel) are the trajectory's and
    // sim::validate's; these are the keys' ranges.
    auto in = [](const char* key, double v, double lo, double hi, const char* unit = "") {
      if (!(v >= lo && v <= hi))
        throw std::invalid_argument(std::string("experiment.") + key + " = " + control::format_number(v) + unit +
                                    " is out of range [" + control::format_number(lo) + ", " + control::format_number(hi) + "]");
    };
    in("lines", s.lines, 1, 4096);
    in("pixels", s.pixels, 2, kMaxLinePixels);
    in("frames", s.frames, 0, 1000);  // 0 (continuous): the services' (sim::validate refuses it offline)
    in("turnaround", s.turnaround, 0.0, 0.5);
    in("slow_range_um", s.slow_range_um, 0.0, 200.0, " um");
  }
  if (s.move()) {
    // The move's own checks (its travel, its profile's bounds) are the trajectory's and
    // sim::validate's; these are the keys' ranges.
    auto in = [](const char* key, double v, double lo, double hi, const char* unit, bool open_lo) {
      if (!((open_lo ? v > lo : v >= lo) && v <= hi))
        throw std::invalid_argument(std::string("experiment.") + key + " = " + control::format_number(v) + unit +
                                    " is out of range " + (open_lo ? "(" : "[") + control::format_number(lo) + ", " +
                                    control::format_number(hi) + "]");
    };
    if (!(std::isfinite(s.distance_um) && s.distance_um != 0.0 && std::abs(s.distance_um) <= 100.0))
      throw std::invalid_argument("experiment.distance_um = " + control::format_number(s.distance_um) +
                                  " um is out of range [-100, 100] without 0 (a move needs a distance)");
    in("velocity_um_s", s.velocity_um_s, 0.0, 1e7, " um/s", true);
    in("acceleration_um_s2", s.acceleration_um_s2, 0.0, 1e12, " um/s^2", true);
    in("jerk_um_s3", s.jerk_um_s3, 0.0, 1e18, " um/s^3", true);
    in("hold_s", s.hold_s, 0.001, 10.0, " s", false);
    in("settle_band_pct", s.settle_band_pct, 0.0, 50.0, " %", true);
  }
  if (s.table()) {
    if (s.table_x == 0 && s.table_y == 0 && s.table_z == 0)
      throw std::invalid_argument("experiment.table_x, table_y and table_z are all 0: a table run needs a waveform on an axis");
    if (s.table_divider < 1 || s.table_divider > 1000000)
      throw std::invalid_argument("experiment.table_divider = " + std::to_string(s.table_divider) +
                                  " is out of range [1, 1000000] (samples per point)");
    if (s.table_repeats < 0 || s.table_repeats > 1000000)
      throw std::invalid_argument("experiment.table_repeats = " + std::to_string(s.table_repeats) +
                                  " is out of range [0, 1000000] (0: until stopped)");
    if (!(s.hold_s >= 0.001 && s.hold_s <= 10.0))
      throw std::invalid_argument("experiment.hold_s = " + control::format_number(s.hold_s) + " s is out of range [0.001, 10]");
  }
  if (s.identification()) {
    try {
      ident::validate(s.excitation);
    } catch (const std::invalid_argument& e) {
      throw std::invalid_argument(std::string("experiment.") + e.what());
    }
    if (!s.open_loop && std::abs(s.excitation.offset) + s.excitation.amplitude > 100.0)
      throw std::invalid_argument("experiment.excitation_amplitude + |excitation_offset| = " +
                                  control::format_number(std::abs(s.excitation.offset) + s.excitation.amplitude) +
                                  " um: a closed-loop excitation is a reference, within [-100, 100] um");
  }
  const bool unlimited_ok = s.staged() || s.identification() || (allow_unlimited && s.duration_s == 0.0);
  if (!unlimited_ok && (!(s.duration_s > 0.0) || !std::isfinite(s.duration_s) || s.duration_s > 86400.0))
    throw std::invalid_argument("experiment.duration_s = " + control::format_number(s.duration_s) + " s is out of range " +
                                (allow_unlimited ? "(0, 86400], or 0 for until stopped" : "(0, 86400]"));
  if (!(s.amplitude_um > 0.0) || !std::isfinite(s.amplitude_um) || s.amplitude_um > 100.0)
    throw std::invalid_argument("experiment.amplitude_um = " + control::format_number(s.amplitude_um) +
                                " um is out of range (0, 100]");
  if (!(s.fr_hz > 0.0) || !std::isfinite(s.fr_hz) || s.fr_hz > 1000.0)
    throw std::invalid_argument("experiment.fr_hz = " + control::format_number(s.fr_hz) + " Hz is out of range (0, 1000]");
  if (!(s.change_time_s >= 0.0))
    throw std::invalid_argument("experiment.change_time_s = " + control::format_number(s.change_time_s) +
                                " s is out of range [0, inf]");
  if (!(s.initial_estimate_scale > 0.0) || !std::isfinite(s.initial_estimate_scale) || s.initial_estimate_scale > 10.0)
    throw std::invalid_argument("experiment.initial_estimate_scale = " + control::format_number(s.initial_estimate_scale) +
                                " is out of range (0, 10]");
  if (s.initial_estimate) {
    try {
      control::validate(*s.initial_estimate);
    } catch (const std::invalid_argument& e) {
      throw std::invalid_argument(std::string("experiment.initial_estimate: ") + e.what());
    }
  }
}

void validate_change_time(const RunSpec& s) {
  // A bad duration is validate()'s to report.
  if (s.unlimited() || !(s.duration_s > 0.0) || !std::isfinite(s.duration_s)) return;
  if (std::isfinite(s.change_time_s) && s.change_time_s >= s.duration_s)
    throw std::invalid_argument("experiment.change_time_s = " + control::format_number(s.change_time_s) +
                                " s is out of range [0, " + control::format_number(s.duration_s) +
                                "): at or after the end of the run (experiment.duration_s = " +
                                control::format_number(s.duration_s) + " s), so the payload would never change");
}

void validate_axes(const RunSpec& s, int stage_axes) {
  const auto lacks = [&](const std::string& what) {
    throw std::invalid_argument("experiment." + what + ": the stage has " + std::to_string(stage_axes) + " axes (stage.axes = " +
                                std::to_string(stage_axes) + ")");
  };
  if (s.move() && static_cast<int>(s.move_axis) >= stage_axes) lacks(std::string("move_axis = ") + to_string(s.move_axis));
  if (s.table() && s.table_z != 0 && stage_axes < 3) lacks("table_z = " + std::to_string(s.table_z));
}

control::PlantParameters initial_estimate(const RunSpec& s) {
  const control::PlantParameters nominal = control::table1::kWithoutPayload;
  const double k = s.initial_estimate_scale;
  return s.initial_estimate ? *s.initial_estimate : control::PlantParameters{k * nominal.b0, k * nominal.a1, k * nominal.a0};
}

double triangle(double t, double a, double f) noexcept {
  const double ph = t * f - std::floor(t * f);
  return a * (ph < 0.25 ? 4.0 * ph : ph < 0.75 ? 2.0 - 4.0 * ph : 4.0 * ph - 4.0);
}

double reference(const RunSpec& s, double t) noexcept {
  // (A raster's references are its trajectory's: loop::CoreConfig::trajectory.)
  return s.reference == ReferenceKind::kSine ? s.amplitude_um * std::sin(2.0 * M_PI * s.fr_hz * t)
                                             : triangle(t, s.amplitude_um, s.fr_hz);
}

}  // namespace nanomrac::loop
