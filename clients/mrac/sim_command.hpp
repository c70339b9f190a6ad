#pragma once
// `mrac sim`: the paper's experiments offline (Sections IV-B, V) with the same law,
// estimator and twin objects as the services. Exit codes: 0 ok, 2 bad input (the
// message names the value), 3 the estimator or the loop diverged (what and when), 1
// other failures.

#include <iosfwd>
#include <string>

#include <CLI/CLI.hpp>

#include "estimator_flags.hpp"

namespace nanomrac::cli {

struct SimCommand {
  std::string experiment = "payload-step";
  std::string plant = "twin";
  EstimatorFlags est;  // shared with mrac replay
  double duration = 0.0;  // 0: the preset's
  std::string seed = "1";  // parsed by run_sim: [0, 2^64 - 1], refusing a sign (strtoull would wrap -1)
  bool json = false;
  std::string csv;
  std::string plot;
  bool anti_windup = false;
  double amplitude = 0.0;  // 0: the preset's
  bool no_progress = false;
  std::string config;  // the services' YAML (experiment, design, estimator, twin)
  int theta_delay = 1;
  double change_time = 0.0;
  int harmonics = 0;
  double harmonic_rate = 20.0;
  int harmonic_first = 1;
  CLI::App* sub = nullptr;
};

void add_sim_command(CLI::App& app, SimCommand& cmd);
int run_sim(SimCommand& cmd, std::ostream& out, std::ostream& err);

}  // namespace nanomrac::cli
