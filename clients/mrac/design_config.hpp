#pragma once
// Inputs of `mrac design`: defaults (the paper's Table I case 1 and Table II), then a
// YAML file, then explicit flags. Frequencies in Hz here; converted to rad/s for the
// control library.
//
// YAML layout (every key optional; unknown keys are errors):
//   plant:       {b0: 1.97e6, a1: 127, a0: 18.1e6}   # um/(s^2 V), 1/s, 1/s^2
//   design:      {fc: 1100, fm: 900, fl: 900, fs: 40000}   # Hz
//   uncertainty: {gain_increase: 0.9, gain_decrease: 0.0, payload_change: false}

#include <ostream>
#include <stdexcept>
#include <string>

#include "control/loop_analysis.hpp"
#include "control/mrc_design.hpp"
#include "control/plant_model.hpp"
#include "design/design_report.hpp"

namespace nanomrac::cli {

/// The design inputs (common/design/design_report.hpp).
using DesignInputs = design::DesignQuery;

/// A bad input value: the message names it and its allowed range. Exit code 2.
struct InputError : std::runtime_error {
  using std::runtime_error::runtime_error;
};

/// Runs a subcommand body with the CLI's error regime: InputError -> "<name>: error: ..."
/// and exit 2; any other exception -> "<name>: failed: ..." and exit 1.
template <typename F>
int guarded(const char* name, std::ostream& err, F&& body) {
  try {
    return body();
  } catch (const InputError& e) {
    err << name << ": error: " << e.what() << "\n";
    return 2;
  } catch (const std::exception& e) {
    err << name << ": failed: " << e.what() << "\n";
    return 1;
  }
}

/// Overlays the YAML file on `in`. Throws InputError (unreadable file, bad YAML,
/// unknown key, non-numeric value).
void load_design_yaml(const std::string& path, DesignInputs& in);

/// Overlays what `mrac ident` fitted on `in`: its plant.yaml (the layout above) or its
/// ident.json (fit.b0/a1/a0 values, fit.fc_used_hz, excitation's fs). Throws InputError
/// (unreadable, not an ident result, a missing value).
void load_ident_result(const std::string& path, DesignInputs& in);

/// A flag's value as any std::uint64_t (a seed): digits only, so that "-1" is refused rather
/// than wrapped to 2^64 - 1. Throws InputError naming the flag and the range.
std::uint64_t parse_u64(const std::string& flag, const std::string& value);

/// Validates everything (plant, spec, uncertainty); throws InputError.
void validate(const DesignInputs& in);

}  // namespace nanomrac::cli
