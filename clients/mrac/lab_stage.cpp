// `mrac lab`: the runs of the two-axis stage (docs/scanning.md) — a raster scan with its lines as
// they complete, a point-to-point move with its settling, uploaded waveform tables — each
// started through StartRun like every run, then waited for and summarised.
#include <ostream>
#include <string>
#include <vector>

#include "design_config.hpp"
#include "lab_client.hpp"
#include "scan_command.hpp"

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
  while (reader->Read(&l)) {
    ++n;
    err << "  line " << n << " of " << total << " (frame " << l.frame() << ", row " << l.row() << "): RMS error "
        << l.rms_err_um() << " um (" << l.rms_err_pct() << " %)\n";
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

}  // namespace nanomrac::cli::labcli
