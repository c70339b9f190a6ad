#pragma once
// `mrac scan`: a raster scan offline on the twin of a two-axis stage (common/sim/scan.hpp):
// x the configuration's axis (the paper's stage by default), y the slower axis of
// twin::two_axis_stage(), their coupling and a calibration grating under the probe. Prints
// each frame's figures of merit (text, or JSON with --json), the grating pitch measured from
// the image, and with --png the frames as images. Progress per line on a terminal.
// Exit codes: 0 ok, 2 bad input (the message names the value), 3 a fault (the axis and what),
// 1 other failures.
#include <iosfwd>
#include <string>

#include <CLI/CLI.hpp>

namespace nanomrac::cli {

struct ScanCommand {
  std::string config;  // the services' YAML: axis x's design, estimator and twin
  double line_rate = 50.0, range = 6.0, slow_range = 6.0, turnaround = 0.1;
  int lines = 256, pixels = 256, frames = 1;
  std::string slow = "staircase";
  int harmonics = 0;
  double harmonic_rate = 20.0;
  double pitch = 1.0, step_nm = 20.0;
  bool no_coupling = false, no_delay_compensation = false, json = false, no_progress = false;
  std::string png;  // PREFIX: PREFIX-frameN-{trace,retrace}-{cmd,meas}.png
  CLI::App* sub = nullptr;
};

void add_scan_command(CLI::App& app, ScanCommand& c);
int run_scan(ScanCommand& c, std::ostream& out, std::ostream& err);

}  // namespace nanomrac::cli
