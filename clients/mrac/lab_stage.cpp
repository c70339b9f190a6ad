// `mrac lab`: the runs of the two-axis stage (docs/scanning.md) — a raster scan with its lines as
// they complete, a point-to-point move with its settling, uploaded waveform tables — each
// started through StartRun like every run, then waited for and summarised.
#include <ostream>
#include <string>
#include <vector>

#include <unistd.h>

#include <cmath>
#include <cstdio>
#include <iostream>
#include <filesystem>
#include <fstream>
#include <iomanip>

#include <google/protobuf/util/json_util.h>

#include "config/enums.hpp"
#include "design_config.hpp"
#include "ident/excitation.hpp"
#include "ident_command.hpp"
#include "lab_client.hpp"
#include "scan_command.hpp"
#include "sim/ident.hpp"
#include "terminal.hpp"

namespace nanomrac::cli::labcli {

namespace {
void print_or_json(const LabCommand& c, std::ostream& out, const v1::Run& r) {
  if (c.json) out << json_of(r) << "\n";
  else print_run(out, r);
}
}  // namespace

// `mrac lab scan`: a raster of the two-axis stage (a run with reference raster), each line
// as it completes on stderr (a progress line), then the scan's frames' figures.
int stage_scan(Client& cl, const LabCommand& c, std::ostream& out, std::ostream& err) {
  v1::RunSpec s;
  s.set_preset("stationary-1");
  s.set_reference(v1::REFERENCE_RASTER);
  s.set_fr_hz(c.line_rate);
  s.set_amplitude_um(0.5 * c.range);
  s.set_slow_range_um(c.slow_range < 0 ? c.range : c.slow_range);
  s.set_lines(c.lines);
  s.set_pixels(c.pixels);
  s.set_frames(c.frames);
  s.set_turnaround(c.turnaround);
  if (c.slow == "staircase") s.set_slow(v1::SLOW_MODE_STAIRCASE);
  else if (c.slow == "ramp") s.set_slow(v1::SLOW_MODE_RAMP);
  else throw Failure{2, "--slow = '" + c.slow + "' is unknown (allowed: staircase, ramp)"};
  const auto r = start_run(cl, c, s);
  err << "started " << r.name() << ": a " << c.lines << " x " << c.pixels << " scan at " << c.line_rate << " Hz\n";
  v1::StreamScanLinesRequest sreq;
  sreq.set_run(r.name());
  grpc::ClientContext ctx;
  cl.prepare(ctx, 0);
  auto reader = cl.stub().StreamScanLines(&ctx, sreq);
  v1::ScanLine l;
  const std::uint64_t total = static_cast<std::uint64_t>(c.lines) * c.frames;
  std::uint64_t n = 0;
  // On a terminal, one progress line (lines done, time left, the last line's RMS error); in a
  // pipe, a line per scan line (a log of the scan's course).
  const bool tty = &err == &std::cerr && ::isatty(STDERR_FILENO) != 0;
  ProgressBar bar("scan");
  while (reader->Read(&l)) {
    ++n;
    if (tty) {
      char e[64];
      std::snprintf(e, sizeof e, "line RMS %.3g nm", 1e3 * l.rms_err_um());
      bar.update(static_cast<std::size_t>(n), static_cast<std::size_t>(total), e);
    } else {
      err << "  line " << n << " of " << total << " (frame " << l.frame() << ", row " << l.row() << "): RMS error "
          << l.rms_err_um() << " um (" << l.rms_err_pct() << " %)\n";
    }
  }
  if (const grpc::Status st = reader->Finish(); !st.ok())
    throw Failure{1, "StreamScanLines: " + st.error_message()};
  const auto done = wait_run(cl, c, r.name(), err);
  v1::GetScanRequest greq;
  greq.set_run(r.name());
  const auto sc = cl.call<v1::GetScanRequest, v1::Scan>("GetScan", &v1::Lab::Stub::GetScan, greq);
  if (c.json) out << json_of(sc) << "\n";
  else {
    out << r.name() << ": " << sc.lines_done() << " of " << sc.lines_total() << " lines, " << sc.end()
        << (sc.reason().empty() ? "" : " (" + sc.reason() + ")") << "\n";
    for (const auto& f : sc.frames_done())
      out << "  frame " << f.frame() << ": fast-axis RMS error " << f.rms_err_um() << " um (" << f.rms_err_pct()
          << " % of the range), max " << f.max_err_um() << " um; trace/retrace mismatch " << f.mismatch_px()
          << " px (measured positions " << f.mismatch_measured_px() << " px); " << f.unsettled() << " unsettled lines\n";
  }
  return run_exit(done);
}

// `mrac lab move`: a point-to-point move of one axis of the two-axis stage (a run with
// reference move), then its summary with the settling (the stage's, the reference model's, the
// profile's), as `mrac move` gives them offline.
int stage_move(Client& cl, const LabCommand& c, std::ostream& out, std::ostream& err) {
  v1::RunSpec s;
  s.set_preset("stationary-1");
  s.set_reference(v1::REFERENCE_MOVE);
  s.set_move_axis(c.axis == "z" ? v1::STAGE_AXIS_Z : c.axis == "y" ? v1::STAGE_AXIS_Y : v1::STAGE_AXIS_X);
  s.set_distance_um(c.distance);
  s.set_step(c.step);
  if (c.velocity > 0) s.set_velocity_um_s(c.velocity);
  if (c.acceleration > 0) s.set_acceleration_um_s2(c.acceleration);
  if (c.jerk > 0) s.set_jerk_um_s3(c.jerk);
  if (c.hold_ms > 0) s.set_hold_s(1e-3 * c.hold_ms);
  if (c.band_pct > 0) s.set_settle_band_pct(c.band_pct);
  const auto r = start_run(cl, c, s);
  err << "started " << r.name() << ": a move of axis " << c.axis << " by " << c.distance << " um"
      << (c.step ? " (a step)" : "") << "\n";
  const auto done = wait_run(cl, c, r.name(), err);
  print_or_json(c, out, done);
  return run_exit(done);
}

// `mrac lab wave`: each axis's table from a file (as `mrac wave` reads it), uploaded
// (UploadWaveform: its id on stderr), then played (a run with reference table) and its summary.
int stage_wave(Client& cl, const LabCommand& c, std::ostream& out, std::ostream& err) {
  if (c.x_table.empty() && c.y_table.empty() && c.z_table.empty())
    throw Failure{2, "wave: give --x-table, --y-table, --z-table, or several"};
  std::uint64_t ids[3] = {0, 0, 0};
  const std::string* files[3] = {&c.x_table, &c.y_table, &c.z_table};
  const char* flags[3] = {"--x-table", "--y-table", "--z-table"};
  for (int a = 0; a < 3; ++a) {
    if (files[a]->empty()) continue;
    std::vector<double> points;
    try {
      points = read_table_file(*files[a], flags[a]);
    } catch (const InputError& e) {
      throw Failure{2, e.what()};
    }
    v1::UploadWaveformRequest up;
    up.set_request_id(request_id());
    for (double v : points) up.add_points_um(v);
    const auto w = cl.call<v1::UploadWaveformRequest, v1::Waveform>("UploadWaveform", &v1::Lab::Stub::UploadWaveform, up);
    err << "uploaded " << w.name() << " for axis " << (a == 0 ? "x" : a == 1 ? "y" : "z") << ": " << w.points() << " points, " << w.min_um()
        << " .. " << w.max_um() << " um\n";
    ids[a] = w.id();
  }
  v1::RunSpec s;
  s.set_preset("stationary-1");
  s.set_reference(v1::REFERENCE_TABLE);
  s.set_table_x(ids[0]);
  s.set_table_y(ids[1]);
  if (ids[2] != 0) s.set_table_z(ids[2]);
  s.set_table_divider(c.table_divider);
  s.set_table_repeats(c.table_repeats);
  s.set_table_interpolate(c.interpolate);
  if (c.hold_ms > 0) s.set_hold_s(1e-3 * c.hold_ms);
  const auto r = start_run(cl, c, s);
  err << "started " << r.name() << ": the tables, " << c.table_repeats << " time(s), a point every " << c.table_divider
      << " samples\n";
  const auto done = wait_run(cl, c, r.name(), err);
  print_or_json(c, out, done);
  return run_exit(done);
}

namespace {
ident::Estimate est(const v1::Uncertain& u) { return {u.value(), u.sigma()}; }

/// The gateway's identification as mrac ident writes its own: response.csv, ident.json, plant.yaml.
void write_identification(const std::string& dir, const v1::Identification& id) {
  std::error_code ec;
  std::filesystem::create_directories(dir, ec);
  if (ec) throw Failure{2, "--out " + dir + ": " + ec.message()};
  ident::FitResult f;
  f.b0 = est(id.b0()), f.a1 = est(id.a1()), f.a0 = est(id.a0());
  f.f0_hz = est(id.f0_hz()), f.zeta = est(id.zeta()), f.dc_gain = est(id.dc_gain_um_per_v());
  if (id.has_fc_hz()) f.fc_hz = est(id.fc_hz());
  f.lines = static_cast<int>(id.lines());
  f.model.stage = {id.b0().value(), id.a1().value(), id.a0().value()};
  for (const auto& m : id.modes()) f.model.modes.push_back({m.f_hz().value(), m.zeta().value(), m.gain_um_per_v().value()});
  f.model.fc_hz = id.fc_used_hz();
  f.model.fs = id.fs_hz();
  std::vector<std::complex<double>> h, model;
  for (int j = 0; j < id.f_hz_size(); ++j) {
    h.emplace_back(id.re(j), id.im(j));
    model.push_back(ident::model_response(f.model, id.f_hz(j)));
  }
  const auto pm = unwrapped_deg(h), pf = unwrapped_deg(model);
  {
    std::ofstream o(dir + "/response.csv");
    o << "f_hz,mag_db,phase_deg,coherence,re_um_per_v,im_um_per_v,fit_mag_db,fit_phase_deg\n" << std::setprecision(10);
    for (int j = 0; j < id.f_hz_size(); ++j)
      o << id.f_hz(j) << ',' << 20.0 * std::log10(std::abs(h[j])) << ',' << pm[j] << ',' << id.coherence(j) << ',' << id.re(j) << ','
        << id.im(j) << ',' << 20.0 * std::log10(std::abs(model[j])) << ',' << pf[j] << '\n';
    o.close();
    if (!o) throw Failure{1, "--out " + dir + ": write failed (response.csv)"};
  }
  {
    std::string j;
    google::protobuf::util::JsonPrintOptions opt;
    opt.add_whitespace = true;
    opt.preserve_proto_field_names = true;
    (void)google::protobuf::util::MessageToJsonString(id, &j, opt);
    std::ofstream o(dir + "/ident.json");
    o << j;
    o.close();
    if (!o) throw Failure{1, "--out " + dir + ": write failed (ident.json)"};
  }
  write_plant_yaml(dir + "/plant.yaml", f, id.run() + " through the gateway, " + std::to_string(id.lines()) + " lines");
}
}  // namespace

// `mrac lab ident`: an identification run (reference EXCITATION) started, waited for, and its
// response and fit from the gateway (GetIdentification), printed and, with --out, written.
namespace {
/// The run of an identification: mrac ident's own (sim::identification_run) of these flags, on the
/// wire as lab::to_proto writes every run key; the gateway's configuration does the rest.
sim::IdentConfig ident_config(const LabCommand& c, ident::ExcitationKind kind) {
  sim::IdentConfig ic;
  ic.sim.experiment = loop::preset("stationary-1");
  ident::ExcitationSpec& x = ic.excitation;
  x.kind = kind;
  x.amplitude = c.exc_amplitude > 0.0 ? c.exc_amplitude : c.closed_loop ? 0.2 : 2.0;
  x.offset = c.exc_offset;
  x.f_lo_hz = c.f_lo;
  x.f_hi_hz = c.f_hi;
  x.period = static_cast<int>(c.exc_period);
  x.periods = static_cast<int>(c.exc_periods);
  x.settle_periods = static_cast<int>(c.exc_settle_periods);
  x.lines = static_cast<int>(c.exc_lines);
  x.cycles = static_cast<int>(c.exc_cycles);
  x.settle_s = c.exc_settle;
  ic.closed_loop = c.closed_loop;
  ic.payload = c.payload_at_start;
  return ic;
}

/// Fig. 4 through the services: a stepped sine of one frequency at each amplitude, a run each,
/// the gain |Y/U| from the gateway's response (as mrac ident --sweep offline).
int stage_sweep(Client& cl, const LabCommand& c, std::ostream& out, std::ostream& err) {
  std::vector<double> amplitudes;
  try {
    amplitudes = parse_sweep_amplitudes(c.sweep);
  } catch (const InputError& e) {
    throw Failure{2, e.what()};
  }
  for (std::size_t i = 1; i < amplitudes.size(); ++i)
    if (!(amplitudes[i] > amplitudes[i - 1]))
      throw Failure{2, "sweep amplitude " + control::format_number(amplitudes[i]) + " V: the amplitudes must ascend"};
  sim::IdentConfig ic = ident_config(c, ident::ExcitationKind::kSine);
  ic.closed_loop = false;
  std::vector<std::pair<double, v1::Identification>> got;
  for (double a : amplitudes) {
    ic.excitation = sim::sweep_excitation(ic.excitation, a, c.sweep_frequency, static_cast<int>(c.sweep_cycles), c.sweep_settle);
    const auto r = start_run(cl, c, lab::to_proto(sim::identification_run(ic)));
    err << "started " << r.name() << ": " << c.sweep_frequency << " Hz sine of " << a << " V\n";
    const auto done = wait_run(cl, c, r.name(), err);
    if (run_exit(done) != 0) {
      print_or_json(c, out, done);
      return run_exit(done);
    }
    v1::GetIdentificationRequest q;
    q.set_run(done.name());
    q.set_response_only(true);
    got.emplace_back(a, cl.call<v1::GetIdentificationRequest, v1::Identification>("GetIdentification",
                                                                                  &v1::Lab::Stub::GetIdentification, q));
    if (got.back().second.f_hz_size() != 1) throw Failure{1, done.name() + ": its response has no line at " + std::to_string(c.sweep_frequency) + " Hz"};
  }
  const double g0 = std::hypot(got.front().second.re(0), got.front().second.im(0));
  if (c.json) {
    out << "{\"frequency_hz\": " << c.sweep_frequency << ", \"points\": [";
    for (std::size_t i = 0; i < got.size(); ++i) {
      const double g = std::hypot(got[i].second.re(0), got[i].second.im(0));
      out << (i ? ", " : "") << std::setprecision(17) << "{\"run\": \"" << got[i].second.run() << "\", \"amplitude_v\": " << got[i].first
          << ", \"gain_um_per_v\": " << g << ", \"relative_change\": " << g / g0 - 1.0 << ", \"coherence\": " << got[i].second.coherence(0) << "}";
    }
    out << "]}\n";
    return 0;
  }
  out << "the gain at " << c.sweep_frequency << " Hz against the amplitude (open loop, through the services)\n"
      << "  amplitude (V)   gain (um/V)   change   coherence   run\n";
  for (const auto& [a, id] : got) {
    const double g = std::hypot(id.re(0), id.im(0));
    out << "  " << std::setw(13) << a << std::setw(14) << std::setprecision(6) << g << std::setw(8) << std::fixed << std::setprecision(3)
        << 100 * (g / g0 - 1.0) << " %" << std::setw(11) << std::setprecision(5) << id.coherence(0) << std::defaultfloat << "   "
        << id.run() << "\n";
  }
  return 0;
}
}  // namespace

int stage_ident(Client& cl, const LabCommand& c, std::ostream& out, std::ostream& err) {
  if (!c.sweep.empty()) return stage_sweep(cl, c, out, err);
  ident::ExcitationKind kind;
  try {
    kind = ident::parse_excitation_kind(c.excitation);
  } catch (const std::invalid_argument& e) {
    throw Failure{2, e.what()};
  }
  const v1::RunSpec s = lab::to_proto(sim::identification_run(ident_config(c, kind)));
  const auto r = start_run(cl, c, s);
  err << "started " << r.name() << ": " << c.excitation << ", " << s.excitation_amplitude()
      << (c.closed_loop ? " um reference (closed loop)" : " V at the DAC (open loop)") << " in [" << c.f_lo << ", " << c.f_hi << "] Hz\n";
  const auto done = wait_run(cl, c, r.name(), err);
  if (run_exit(done) != 0) {
    print_or_json(c, out, done);
    return run_exit(done);
  }
  v1::GetIdentificationRequest q;
  q.set_run(done.name());
  q.set_modes(c.modes);
  q.set_fit_fc(c.fit_fc);
  const auto id = cl.call<v1::GetIdentificationRequest, v1::Identification>("GetIdentification", &v1::Lab::Stub::GetIdentification, q);
  if (!c.ident_out.empty()) write_identification(c.ident_out, id);
  if (c.json) {
    std::string j;
    google::protobuf::util::JsonPrintOptions o;
    o.add_whitespace = true;
    o.preserve_proto_field_names = true;
    (void)google::protobuf::util::MessageToJsonString(id, &j, o);
    out << j;
    return 0;
  }
  auto row = [&](const char* name, const v1::Uncertain& e) {
    out << "  " << std::left << std::setw(8) << name << std::right << std::setw(13) << e.value() << " +- " << e.sigma() << "\n";
  };
  out << std::setprecision(6) << id.run() << ": " << id.f_hz_size() << " lines from " << id.samples() << " samples; the fit of eq. (1) ("
      << id.lines() << " lines, rms " << id.rms_db() << " dB, " << id.rms_deg() << " deg):\n";
  row("b0", id.b0());
  row("a1", id.a1());
  row("a0", id.a0());
  row("f0 Hz", id.f0_hz());
  row("zeta", id.zeta());
  row("b0/a0", id.dc_gain_um_per_v());
  if (id.has_fc_hz()) row("fc Hz", id.fc_hz());
  for (const auto& m : id.modes())
    out << "  mode    " << m.f_hz().value() << " Hz +- " << m.f_hz().sigma() << ", zeta " << m.zeta().value() << ", gain "
        << m.gain_um_per_v().value() << " um/V\n";
  if (!c.ident_out.empty())
    out << "  wrote " << c.ident_out << "/{response.csv,ident.json,plant.yaml}; mrac design --from " << c.ident_out << "/plant.yaml\n";
  return 0;
}

}  // namespace nanomrac::cli::labcli
