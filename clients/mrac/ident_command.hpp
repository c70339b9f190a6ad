#pragma once
// `mrac ident`: measure the stage's frequency response on the digital twin offline (issue 24;
// docs/ident.md) — an excitation in open loop (the DAC driven directly, within the guard's
// position and saturation bounds) or in closed loop (the excitation as the reference), the
// response with its coherence, the fit of eq. (1) (b0, a1, a0 of Table I, the higher modes
// the data show, the filters' cut-off when asked) with its uncertainty, the twin's true values
// beside it, and with --out: response.csv, ident.json, plant.yaml (`mrac design --from`) and
// a Fig. 3 style response.png. --sweep A,B,...: Fig. 4, the gain at 10 Hz against the
// amplitude. Exit codes: 0 ok, 2 bad input (the message names the value), 1 other failures
// (the guard ended the run, the ADC clipped, a fit that failed: what and when).
#include <iosfwd>
#include <string>

#include <CLI/CLI.hpp>

#include "ident/fit.hpp"

namespace nanomrac::cli {

struct IdentCommand {
  std::string excitation = "multisine";
  double amplitude = 0.0;  // 0: 2 V open loop, 0.2 um closed loop
  double offset = 0.0;
  double f_lo = 20.0, f_hi = 2000.0;
  int period = 8192, periods = 16, settle_periods = 1, lines = 60, cycles = 40;
  double settle = 0.1;
  std::string noise_seed = "1";
  bool closed_loop = false;
  bool payload = false;
  std::string plant = "twin";
  std::string config;  // the services' YAML (twin, design, guard, experiment's initial estimate)
  int modes = 2;
  bool fit_fc = false;
  double fit_lo = 0.0, fit_hi = 0.0;  // 0: the excitation's band
  std::string sweep;                  // amplitudes (V), comma-separated: Fig. 4
  double sweep_frequency = 10.0;
  int sweep_cycles = 10;
  double sweep_settle = 1.0;
  std::string out;  // a directory
  bool json = false;
  bool no_progress = false;
  CLI::App* sub = nullptr;
};

void add_ident_command(CLI::App& app, IdentCommand& cmd);

/// plant.yaml: mrac design's own layout (design_config.hpp) of the fit, with `what` (the
/// measurement) and the uncertainties as comments: `mrac design --from PATH`.
void write_plant_yaml(const std::string& path, const ident::FitResult& fit, const std::string& what);
/// --sweep's amplitudes (V, comma-separated, each in (0, 200], at least two); throws InputError
/// naming the bad one. (Their order is sim::gain_sweep's to check.)
std::vector<double> parse_sweep_amplitudes(const std::string& list);
/// Unwrapped phase (deg) along ascending frequency.
std::vector<double> unwrapped_deg(const std::vector<std::complex<double>>& h);
int run_ident(IdentCommand& cmd, std::ostream& out, std::ostream& err);

}  // namespace nanomrac::cli
