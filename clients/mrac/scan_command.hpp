#pragma once
// `mrac scan`: a raster scan offline on the twin of a two-axis stage (common/sim/scan.hpp):
// x the configuration's axis (the paper's stage by default), y, their coupling and the sample
// under the probe from its stage section (default twin::two_axis_stage(): a slower y, 1 % and
// 0.5 % coupling, a 1 um grating). Prints
// each frame's figures of merit (text, or JSON with --json), the grating pitch measured from
// the image, and with --png the frames as images. Progress per line on a terminal.
// Exit codes: 0 ok, 2 bad input (the message names the value), 3 a fault (the axis and what),
// 1 other failures.
#include <iosfwd>
#include <string>
#include <vector>

#include <CLI/CLI.hpp>
#include <nlohmann/json.hpp>

#include "scan/image.hpp"

namespace nanomrac::cli {

struct ScanCommand {
  std::string config;  // the services' YAML: axis x's design, estimator and twin
  double line_rate = 50.0, range = 6.0, slow_range = 6.0, turnaround = 0.1;
  int lines = 256, pixels = 256, frames = 1;
  std::string slow = "staircase";
  int harmonics = -1;          // -1: the configuration's loop.harmonics
  double harmonic_rate = -1.0;  // -1: the configuration's loop.harmonic_rate
  double pitch = -1.0, step_nm = -1.0;  // < 0: the configuration's stage.surface
  std::string csv;                       // every sample of every axis
  bool no_coupling = false, no_delay_compensation = false, json = false, no_progress = false;
  std::string png;  // PREFIX: PREFIX-frameN-{trace,retrace}-{cmd,meas}.png
  CLI::App* sub = nullptr;
};

void add_scan_command(CLI::App& app, ScanCommand& c);
int run_scan(ScanCommand& c, std::ostream& out, std::ostream& err);

// `mrac move`: a point-to-point move of one axis of the same two-axis stage (the other holds),
// jerk-limited (scan::Move) or a step, and its settling: the time from the move's start until
// the measured position stays within +-band % of the distance around the target, beside the
// reference model's own (y_m = Wm r, in the same run) and the profile's (r).
struct MoveCommand {
  std::string config;
  double distance = 1.0;  // um, from 0
  std::string axis = "x";
  double velocity = 1000.0, acceleration = 1.0e6, jerk = 1.0e9;  // the profile's bounds
  bool step = false;      // r jumps to the target on the first sample
  double band_pct = 1.0, hold_ms = 30.0;
  bool json = false;
  CLI::App* sub = nullptr;
};

void add_move_command(CLI::App& app, MoveCommand& c);

// `mrac wave`: waveforms offline on the two-axis twin, one per axis, started on the same
// sample (the trajectory's synchronised start): an uploaded table (a file of points in um, one
// per line; up to 262 144 per axis, one point every --divider samples, held or interpolated,
// --repeats times) or a sine (AMPLITUDE,FREQUENCY[,OFFSET]: um, Hz, um, --cycles cycles); an
// axis given neither holds at 0. Prints each axis's tracking (y - y_m) and final estimate (text
// or --json), every sample with --csv.
struct WaveCommand {
  std::string config;
  std::string x_table, y_table, z_table, x_sine, y_sine, z_sine, csv;
  unsigned divider = 1, repeats = 1, cycles = 10;
  bool interpolate = false, json = false;
  double hold_ms = 10.0;
  CLI::App* sub = nullptr;
};

void add_wave_command(CLI::App& app, WaveCommand& c);
/// A waveform table file (um, one point per line; blank lines and '#' comments skipped): its
/// points (mrac wave, mrac lab wave). Throws InputError naming the file and the bad line.
std::vector<double> read_table_file(const std::string& path, const char* flag);
int run_wave(WaveCommand& c, std::ostream& out, std::ostream& err);

/// A frame's figures as `mrac scan --json` and `mrac report` give them (the grating's pitch
/// measured on its trace by measured position, against `pitch_um`).
nlohmann::json frame_json(const scan::FrameMetrics& m, const scan::Image& trace_meas, const scan::Trajectory& t, double pitch_um);
/// PREFIX-frameN-{trace,retrace}-{cmd,meas}.png of a frame (gnuplot; throws std::runtime_error).
void write_frame_pngs(const std::string& prefix, const scan::Frame& f, const scan::Trajectory& t);
int run_move(MoveCommand& c, std::ostream& out, std::ostream& err);

}  // namespace nanomrac::cli
