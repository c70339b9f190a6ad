#pragma once
// The estimator's flags, shared by `mrac sim` (an offline run) and `mrac replay` (a
// recorded run fed to another estimator): the same names, help and parsing in both.
#include <string>

#include <CLI/CLI.hpp>

#include "estimation/estimator.hpp"
#include "loop/run_spec.hpp"

namespace nanomrac::cli {

struct EstimatorFlags {
  std::string prefilter = "paper";
  std::string law = "integral";
  int map_every = 40;
  double kappa = 2.0;
  double alpha0 = 0.001;
  std::string gamma = "5e6,5e1,5e7";
  bool projection = false;
  double dead_zone = 0.0;
  double k2 = 0.01;
  std::string w1 = "475:900";
  double initial_scale = 1.0;
  std::string initial_estimate;  // "b0,a1,a0" overrides the scale
};

/// Whose defaults the flags have: mrac sim's own (shown in --help), or, for mrac replay,
/// the recorded run's settings (the help says so and shows no value).
enum class FlagDefaults { kShown, kRecorded };

void add_estimator_flags(CLI::App* sub, EstimatorFlags& f, FlagDefaults defaults = FlagDefaults::kShown);

/// Overlays the flags on `e` and the run's initial estimate: every flag when `all`, else
/// only those given on the command line. Throws std::invalid_argument naming the flag.
void apply_estimator_flags(const CLI::App* sub, const EstimatorFlags& f, bool all, estimation::EstimatorConfig& e,
                           loop::RunSpec& run);

/// "X,Y,Z" -> three numbers; throws std::invalid_argument naming `flag`.
Eigen::Vector3d parse_triple(const std::string& s, const char* flag);

}  // namespace nanomrac::cli
