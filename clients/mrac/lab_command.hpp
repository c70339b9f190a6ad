#pragma once
// `mrac lab`: the remote client of mrac-gateway (gRPC, TLS, bearer token): status, health,
// watch, config get|validate|apply, design, run start|stop|wait|show|list, samples,
// estimates, lease acquire|renew|release|break|show, the run commands (abort,
// clear-fault, payload, freeze, resume, reset-estimator) and record start|stop|list|status|
// download (mrac-recorder's files through the gateway). Without flags it reads
// NANOMRAC_SERVER, NANOMRAC_TOKEN_FILE and NANOMRAC_CA (deploy/lab.sh writes them).
// Exit codes as `mrac ctl`: 0 ok, 2 bad input (INVALID_ARGUMENT), 3 the run ended in
// fault, 4 refused (FAILED_PRECONDITION, PERMISSION_DENIED, UNAUTHENTICATED), 5 no answer
// (UNAVAILABLE, DEADLINE_EXCEEDED), 1 anything else; and 6 (`config validate`): the file is
// valid but its design fails the robustness test eq. (10) — not 2, the file is not wrong
// (apply accepts it), and not 3, nothing ran.
#include <ostream>
#include <string>
#include <vector>

#include <CLI/CLI.hpp>

namespace nanomrac::lab::v1 {
class StageStatus;
class ValidateConfigResponse;
}  // namespace nanomrac::lab::v1

namespace nanomrac::cli {

/// `mrac lab config validate`: the file is valid, its design fails eq. (10).
inline constexpr int kExitNotRobust = 6;

struct LabCommand {
  CLI::App* sub = nullptr;
  std::string server, token_file, ca, client_cert, client_key;
  bool insecure = false, json = false;
  double timeout_s = 10.0;
  // subcommands
  CLI::App *status = nullptr, *health = nullptr, *watch = nullptr, *config = nullptr, *config_get = nullptr,
           *config_validate = nullptr, *config_apply = nullptr, *design = nullptr, *run = nullptr, *run_start = nullptr,
           *run_stop = nullptr, *run_wait = nullptr, *run_show = nullptr, *run_list = nullptr, *samples = nullptr,
           *estimates = nullptr, *lease = nullptr, *lease_acquire = nullptr, *lease_renew = nullptr,
           *lease_release = nullptr, *lease_break = nullptr, *lease_show = nullptr, *abort = nullptr,
           *clear_fault = nullptr, *payload = nullptr, *freeze = nullptr, *resume = nullptr, *reset = nullptr,
           *record = nullptr, *record_start = nullptr, *record_stop = nullptr, *record_list = nullptr,
           *record_status = nullptr, *record_download = nullptr, *scan = nullptr, *move = nullptr, *wave = nullptr,
           *ident = nullptr;
  std::string file, run_name, csv, preset, clock, on_off, lease_id, reason, request_id, label, recording, output;
  double wait_s = 0.0, duration = -1, change_time = -1, amplitude = -1, fr = -1, ttl = 30;
  bool no_change = false, frozen = false, wait_end = false, payload_at_start = false;
  unsigned decimate = 1, period_ms = 500, count = 0, bode = 0;
  unsigned long long at_k = 0;
  double b0 = 0, a1 = 0, a0 = 0, fc = 0, fm = 0, fl = 0, fs = 0;
  // mrac lab scan
  double line_rate = 50.0, range = 6.0, slow_range = -1.0, turnaround = 0.1;
  unsigned lines = 256, pixels = 256, frames = 1;
  std::string slow = "staircase";
  std::string axis = "x";  // samples, estimates, move: the stage's axis (x, y, or z)
  // mrac lab move (<= 0: the run's default)
  double distance = 1.0, velocity = -1, acceleration = -1, jerk = -1, hold_ms = -1, band_pct = -1;
  bool step = false;
  // mrac lab wave
  std::string x_table, y_table, z_table;
  unsigned table_divider = 1, table_repeats = 1;
  bool interpolate = false;
  // mrac lab ident (docs/ident.md; the defaults are mrac ident's)
  std::string excitation = "multisine", ident_out;
  double exc_amplitude = 0.0, exc_offset = 0.0, f_lo = 20.0, f_hi = 2000.0, exc_settle = 0.1;
  unsigned exc_period = 8192, exc_periods = 16, exc_settle_periods = 1, exc_lines = 60, exc_cycles = 40, modes = 2;
  bool closed_loop = false, fit_fc = false;
  std::string sweep;  // amplitudes (V): Fig. 4 through the services
  double sweep_frequency = 10.0;
  unsigned sweep_cycles = 10;
  double sweep_settle = 1.0;
  // the run book (lab_book.cpp; docs/runs.md): a run's notes, presets, the run list's filters
  CLI::App *run_notes = nullptr, *preset_cmd = nullptr, *preset_create = nullptr, *preset_update = nullptr,
           *preset_show = nullptr, *preset_list = nullptr, *preset_delete = nullptr;
  std::string sample, operator_name, notes, description, since, until, outcome, kind, text, preset_name;
  std::vector<std::string> tags, untags;
  bool clear_tags = false, replace = false;
  unsigned version = 0, expected_version = 0, limit = 0;
};

void add_lab_command(CLI::App& app, LabCommand& c);
int run_lab(LabCommand& c, std::ostream& out, std::ostream& err);

// The text views and exit decisions of run_lab (exposed for tests).

/// `mrac lab status` (and each frame of `watch`).
void print_status(std::ostream& out, const lab::v1::StageStatus& s);
/// A realtime run that missed more than this fraction of its periods is warned of (the loop
/// faults it above its own loop.rt.max_missed_fraction).
inline constexpr double kWarnMissedFraction = 0.01;
/// "WHAT missed N % of its periods (realtime): ..." above kWarnMissedFraction, else "".
std::string missed_warning(double fraction, const std::string& what);
/// `mrac lab config validate FILE`: the gateway's answer for a valid file.
void print_validation(std::ostream& out, const std::string& file, const lab::v1::ValidateConfigResponse& r);
/// Its exit code: 0, or kExitNotRobust when the design does not satisfy eq. (10).
int validation_exit_code(const lab::v1::ValidateConfigResponse& r);

}  // namespace nanomrac::cli
