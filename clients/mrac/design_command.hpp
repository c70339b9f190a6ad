#pragma once
// `mrac design`: the MRC design of Sections III-B and IV-A for given stage parameters
// and tuning, its nominal loop analysis, Bode data, a Fig. 7 style plot, and the grid
// search. Exit codes: 0 ok, 2 bad input (the message names the value and its range),
// 1 other failures (e.g. gnuplot missing).

#include <iosfwd>
#include <string>

#include <CLI/CLI.hpp>

#include "design_config.hpp"

namespace nanomrac::cli {

struct DesignCommand {
  DesignInputs in;
  std::string config;
  std::string from;  // mrac ident's plant.yaml or ident.json
  bool json = false;
  std::string bode_csv;
  std::string plot_png;
  bool grid = false;
  std::string grid_fm = "300:1500:100";
  std::string grid_fl;  // set: fl varies independently of fm
  std::string grid_fc = "500:3000:100";

  // Raw flag values; applied over the config file when given.
  double b0 = 0, a1 = 0, a0 = 0, fc = 0, fm = 0, fl = 0, fs = 0, gain_increase = 0, gain_decrease = 0;
  bool payload_change = false;
  CLI::App* sub = nullptr;
};

/// Registers the subcommand and its flags on `app`.
void add_design_command(CLI::App& app, DesignCommand& cmd);

/// Runs it after parsing. Writes results to `out`, diagnostics to `err`.
int run_design(DesignCommand& cmd, std::ostream& out, std::ostream& err);

}  // namespace nanomrac::cli
