#include "scan_command.hpp"

#include <chrono>
#include <cstdio>
#include <cmath>
#include <fstream>
#include <iomanip>
#include <memory>
#include <ostream>

#include <nlohmann/json.hpp>

#include "config/service_config.hpp"
#include "design_config.hpp"
#include "gnuplot.hpp"
#include "scan/analysis.hpp"
#include "sim/scan.hpp"
#include "terminal.hpp"

namespace nanomrac::cli {

using json = nlohmann::json;

namespace {

constexpr const char* kConfigHelp =
    "the services' YAML: axis x's design, estimator and twin, and the stage section (axis y, coupling, sample; default: the paper's)";

// Axis x's run of a services' YAML (its experiment section the run), or the paper's.
sim::SimConfig axis_x_of(const std::string& path) {
  if (path.empty()) return sim::SimConfig{};
  try {
    const config::ServiceConfig sc = config::load_service_config(path);
    config::validate(sc);  // as mrac-loop checks it on configure (the stage section's ranges too)
    return sim::from_config(sc, sc.run);
  } catch (const std::invalid_argument& e) {
    throw InputError(e.what());
  }
}

}  // namespace

void add_scan_command(CLI::App& app, ScanCommand& c) {
  auto* s = app.add_subcommand("scan", "a raster scan offline on the twin of a two-axis stage: images and their figures of merit");
  c.sub = s;
  s->add_option("--config", c.config, kConfigHelp);
  s->add_option("--line-rate", c.line_rate, "fast-axis lines per second (Hz; fs / rate an even number of samples)")->capture_default_str();
  s->add_option("--range", c.range, "fast-axis range, peak to peak (um)")->capture_default_str();
  s->add_option("--slow-range", c.slow_range, "slow-axis range (um)")->capture_default_str();
  s->add_option("--lines", c.lines, "lines per frame")->capture_default_str();
  s->add_option("--pixels", c.pixels, "pixels per line")->capture_default_str();
  s->add_option("--frames", c.frames, "frames (up, down, ...)")->capture_default_str();
  s->add_option("--turnaround", c.turnaround, "fraction of each half-line spent turning, [0, 0.5]")->capture_default_str();
  s->add_option("--slow", c.slow, "staircase | ramp")->capture_default_str();
  s->add_option("--harmonics", c.harmonics,
                "the fast axis's harmonic feedforward: odd harmonics (0: off; default: the configuration's loop.harmonics, 0)");
  s->add_option("--harmonic-rate", c.harmonic_rate, "its adaptation rate (1/s; default: the configuration's loop.harmonic_rate, 20)");
  s->add_option("--pitch", c.pitch, "the grating's pitch (um; default: the configuration's stage.surface.pitch_um, 1)");
  s->add_option("--step", c.step_nm, "the grating's step height (nm; default: the configuration's stage.surface.step_um, 20 nm)");
  s->add_flag("--no-coupling", c.no_coupling, "the axes uncoupled (the configuration's stage.coupling set to 0)");
  s->add_flag("--no-delay-compensation", c.no_delay_compensation,
              "image every sample at its own r and y (without the design's command and sensor delays)");
  s->add_option("--csv", c.csv, "FILE: every sample of every axis (k,t_s,axis,r_um,y_m_um,y_um,u_v; axis 0 x, 1 y)");
  s->add_option("--png", c.png, "PREFIX: each frame's images, PREFIX-frameN-{trace,retrace}-{cmd,meas}.png");
  s->add_flag("--json", c.json, "the figures as JSON");
  s->add_flag("--no-progress", c.no_progress, "no progress bar");
}

void add_move_command(CLI::App& app, MoveCommand& c) {
  auto* s = app.add_subcommand("move", "a point-to-point move of one axis offline on the stage's twin, and its settling time");
  c.sub = s;
  s->add_option("--config", c.config, kConfigHelp);
  s->add_option("--distance", c.distance, "the move (um, from 0)")->capture_default_str();
  s->add_option("--axis", c.axis, "x | y | z (z: a stage of 3 axes, the configuration's stage.axes)")->capture_default_str();
  s->add_option("--velocity", c.velocity, "the profile's |velocity| bound (um/s)")->capture_default_str();
  s->add_option("--acceleration", c.acceleration, "its |acceleration| bound (um/s^2)")->capture_default_str();
  s->add_option("--jerk", c.jerk, "its |jerk| bound (um/s^3)")->capture_default_str();
  s->add_flag("--step", c.step, "a step instead: r at the target from the first sample");
  s->add_option("--band", c.band_pct, "the settling band (% of the distance)")->capture_default_str();
  s->add_option("--hold", c.hold_ms, "time held after the profile's end (ms)")->capture_default_str();
  s->add_flag("--json", c.json, "the figures as JSON");
}

void add_wave_command(CLI::App& app, WaveCommand& c) {
  auto* s = app.add_subcommand("wave", "waveforms offline on the stage's twin (a table or a sine per axis, one start): "
                                       "each axis's tracking");
  c.sub = s;
  s->add_option("--config", c.config, kConfigHelp);
  s->add_option("--x-table", c.x_table, "FILE: axis x's table (um, one point per line; '#' comments)");
  s->add_option("--y-table", c.y_table, "FILE: axis y's table");
  s->add_option("--x-sine", c.x_sine, "AMPLITUDE,FREQUENCY[,OFFSET]: axis x's sine (um, Hz, um)");
  s->add_option("--y-sine", c.y_sine, "AMPLITUDE,FREQUENCY[,OFFSET]: axis y's sine");
  s->add_option("--z-table", c.z_table, "FILE: axis z's table (a stage of 3 axes: the configuration's stage.axes)");
  s->add_option("--z-sine", c.z_sine, "AMPLITUDE,FREQUENCY[,OFFSET]: axis z's sine (a stage of 3 axes)");
  s->add_option("--divider", c.divider, "samples per table point")->capture_default_str()->check(CLI::Range(1u, 1000000u));
  s->add_option("--repeats", c.repeats, "times each table is played")->capture_default_str()->check(CLI::Range(1u, 1000000u));
  s->add_flag("--interpolate", c.interpolate, "a table's points joined linearly (else each held)");
  s->add_option("--cycles", c.cycles, "a sine's cycles")->capture_default_str()->check(CLI::Range(1u, 1000000u));
  s->add_option("--hold", c.hold_ms, "time held after the last waveform's end (ms)")->capture_default_str();
  s->add_option("--csv", c.csv, "FILE: every sample of every axis (k,t_s,axis,r_um,y_m_um,y_um,u_v)");
  s->add_flag("--json", c.json, "the figures as JSON");
}

namespace {

json num(double v) { return std::isfinite(v) ? json(v) : json(nullptr); }

// Each axis's figures of an offline run of the stage (mrac scan, mrac wave).
json axes_json(const sim::ScanResult& res) {
  json axes = json::array();
  for (std::size_t a = 0; a < res.axes.size(); ++a) {
    const sim::AxisSummary& s = res.axes[a];
    axes.push_back({{"axis", a == 0 ? "x" : a == 1 ? "y" : "z"}, {"rmse_um", num(s.tracking.rmse_um)},
                    {"max_err_um", num(s.tracking.max_err_um)}, {"theta_applied", s.theta_applied}, {"refusals", s.refusals},
                    {"final_estimate", {{"b0", s.final_estimate.b0}, {"a1", s.final_estimate.a1}, {"a0", s.final_estimate.a0}}}});
  }
  return axes;
}

// A fault of the run (the axis named in its text), into the JSON and on err; the exit code.
int fault_of(const sim::ScanResult& res, const char* command, json& j, std::ostream& err) {
  if (!res.diverged) return 0;
  j["fault"] = {{"what", res.diverged_what}, {"at_s", res.diverged_at_s}};
  err << command << ": fault: " << res.diverged_what << " at t = " << res.diverged_at_s << " s\n";
  return 3;
}

// AMPLITUDE,FREQUENCY[,OFFSET].
scan::SineSpec parse_sine(const std::string& text, const char* flag, unsigned cycles) {
  std::vector<double> p;
  std::size_t at = 0;
  while (at <= text.size()) {
    const std::size_t comma = text.find(',', at);
    const std::string part = text.substr(at, comma == std::string::npos ? std::string::npos : comma - at);
    std::size_t used = 0;
    double x = 0.0;
    try {
      x = std::stod(part, &used);
    } catch (const std::exception&) {
      used = 0;
    }
    if (used == 0 || used != part.size() || !std::isfinite(x))
      throw InputError(std::string(flag) + " = '" + text + "': AMPLITUDE,FREQUENCY[,OFFSET] (um, Hz, um)");
    p.push_back(x);
    if (comma == std::string::npos) break;
    at = comma + 1;
  }
  if (p.size() < 2 || p.size() > 3) throw InputError(std::string(flag) + " = '" + text + "': AMPLITUDE,FREQUENCY[,OFFSET] (um, Hz, um)");
  scan::SineSpec s;
  s.amplitude_um = p[0];
  s.frequency_hz = p[1];
  s.offset_um = p.size() == 3 ? p[2] : 0.0;
  s.cycles = cycles;
  return s;
}

}  // namespace

// A table file: one point (um) per line, blank lines and '#' comments skipped; a bad line is
// named with its number. The trajectory checks the count against kMaxTablePoints.
std::vector<double> read_table_file(const std::string& path, const char* flag) {
  std::ifstream in(path);
  if (!in) throw InputError(std::string(flag) + " " + path + ": cannot open the file");
  std::vector<double> v;
  std::string line;
  for (std::size_t n = 1; std::getline(in, line); ++n) {
    const std::size_t b = line.find_first_not_of(" \t\r");
    if (b == std::string::npos || line[b] == '#') continue;
    std::size_t used = 0;
    double x = 0.0;
    try {
      x = std::stod(line.substr(b), &used);
    } catch (const std::exception&) {
      used = 0;
    }
    const std::size_t rest = used == 0 ? 0 : line.find_first_not_of(" \t\r", b + used);
    if (used == 0 || rest != std::string::npos || !std::isfinite(x))
      throw InputError(std::string(flag) + " " + path + ": line " + std::to_string(n) + " '" + line +
                       "' is not a point in um (one finite number per line)");
    v.push_back(x);
  }
  if (v.empty()) throw InputError(std::string(flag) + " " + path + ": no points");
  return v;
}

int run_wave(WaveCommand& c, std::ostream& out, std::ostream& err) {
  return guarded("mrac wave", err, [&]() -> int {
    const sim::SimConfig x = axis_x_of(c.config);
    std::array<scan::AxisWave, scan::kMaxAxes> w{};
    const std::array<const std::string*, scan::kMaxAxes> table{&c.x_table, &c.y_table, &c.z_table},
        sine{&c.x_sine, &c.y_sine, &c.z_sine};
    const char* table_flag[] = {"--x-table", "--y-table", "--z-table"};
    const char* sine_flag[] = {"--x-sine", "--y-sine", "--z-sine"};
    for (int a = 0; a < scan::kMaxAxes; ++a) {
      if (a >= x.stage.axes && !(table[a]->empty() && sine[a]->empty()))
        throw InputError(std::string(table[a]->empty() ? sine_flag[a] : table_flag[a]) + ": the stage has " +
                         std::to_string(x.stage.axes) + " axes (stage.axes = " + std::to_string(x.stage.axes) +
                         " in the configuration), no axis z");
      if (!table[a]->empty() && !sine[a]->empty())
        throw InputError(std::string(table_flag[a]) + " and " + sine_flag[a] + ": one waveform per axis");
      if (!table[a]->empty()) {
        w[a].kind = scan::WaveKind::kTable;
        w[a].table.points_um = read_table_file(*table[a], table_flag[a]);
        w[a].table.divider = c.divider;
        w[a].table.repeats = c.repeats;
        w[a].table.interpolate = c.interpolate;
      } else if (!sine[a]->empty()) {
        w[a].kind = scan::WaveKind::kSine;
        w[a].sine = parse_sine(*sine[a], sine_flag[a], c.cycles);
      }
    }
    if (w[0].kind == scan::WaveKind::kHold && w[1].kind == scan::WaveKind::kHold && w[2].kind == scan::WaveKind::kHold)
      throw InputError("no waveform: give --x-table, --y-table, --z-table, --x-sine, --y-sine or --z-sine");
    if (!(c.hold_ms >= 0.0 && c.hold_ms <= 10000.0)) throw InputError("--hold = " + std::to_string(c.hold_ms) + " ms: out of range [0, 10000]");
    sim::ScanConfig cfg;
    try {
      cfg = sim::axis_waves(x, w, 1e-3 * c.hold_ms);
    } catch (const std::invalid_argument& e) {
      throw InputError(e.what());
    }
    std::ofstream csv;
    if (!c.csv.empty()) {
      csv.open(c.csv);
      if (!csv) throw InputError("--csv " + c.csv + ": cannot open the file for writing");
      csv << "k,t_s,axis,r_um,y_m_um,y_um,u_v\n" << std::setprecision(17);
    }
    const double fs = cfg.trajectory.fs;
    const int n_axes = static_cast<int>(cfg.axes.size());
    const scan::Trajectory traj(cfg.trajectory);
    sim::ScanResult res;
    try {
      res = sim::scan(cfg, {}, [&](std::uint64_t k, const loop::LoopSample* s) {
        if (!csv.is_open()) return;
        for (int a = 0; a < n_axes; ++a)
          csv << k << ',' << static_cast<double>(k) / fs << ',' << a << ',' << s[a].r << ',' << s[a].ym << ',' << s[a].y
              << ',' << s[a].u << '\n';
      });
    } catch (const std::invalid_argument& e) {
      throw InputError(e.what());
    }
    const char* kinds[] = {"hold", "move", "sine", "table"};
    json j{{"wave", {{"samples", res.samples}, {"trajectory_samples", traj.length()}, {"lead_in", traj.lead_in()}, {"fs", fs}}},
           {"axes", json::array()}};
    j["axes"] = axes_json(res);
    for (int a = 0; a < n_axes; ++a) {
      json& ax = j["axes"].at(static_cast<std::size_t>(a));
      ax["waveform"] = kinds[static_cast<int>(w[a].kind)];
      if (w[a].kind == scan::WaveKind::kTable) ax["points"] = w[a].table.points_um.size();
    }
    const int code = fault_of(res, "mrac wave", j, err);
    if (c.json) {
      out << j.dump(2) << "\n";
    } else {
      out << "wave: " << res.samples << " samples (" << static_cast<double>(res.samples) / fs << " s), every axis from sample "
          << traj.lead_in() << "\n";
      for (const auto& ax : j["axes"])
        out << "  axis " << ax["axis"].get<std::string>() << " (" << ax["waveform"].get<std::string>()
            << "): tracking |y - y_m| RMS " << ax["rmse_um"] << " um, max " << ax["max_err_um"] << " um\n";
    }
    return code;
  });
}

static void write_scan_png(const std::string& file, const scan::Image& im, const scan::Trajectory& t, const std::string& title) {
  TempFile data("scan");
  {
    std::ofstream f(data.path());
    f.precision(9);
    for (int r = 0; r < im.lines; ++r) {
      for (int p = 0; p < im.pixels; ++p) {
        const double v = im.at(r, p);
        f << (p ? " " : "");
        if (std::isfinite(v))
          f << 1e3 * v;
        else
          f << "NaN";
      }
      f << "\n";
    }
  }
  const double x0 = t.linear_start_um(), w = t.pixel_um();
  const double y0 = t.row_y_um(0), dy = im.lines > 1 ? t.row_y_um(1) - t.row_y_um(0) : 1.0;
  run_gnuplot("set terminal pngcairo size 900,820\nset output " + gnuplot_quote(file) + "\nset title '" + title +
              "'\nset xlabel 'x (um)'\nset ylabel 'y (um)'\nset cblabel 'height (nm)'\nset size ratio -1\nset palette grey\n"
              "plot " + gnuplot_quote(data.path()) + " matrix using (" + std::to_string(x0) + " + ($1 + 0.5) * " +
              std::to_string(w) + "):(" + std::to_string(y0) + " + $2 * " + std::to_string(dy) +
              "):3 with image notitle\n");
}


nlohmann::json frame_json(const scan::FrameMetrics& m, const scan::Image& trace_meas, const scan::Trajectory& t, double pitch_um) {
  const scan::PitchResult p = scan::grating_pitch(trace_meas, t.linear_start_um(), t.pixel_um());
  return {{"frame", m.frame}, {"rms_err_um", num(m.rms_err_um)}, {"rms_err_pct", num(m.rms_err_pct)},
          {"max_err_um", num(m.max_err_um)}, {"max_err_pct", num(m.max_err_pct)}, {"mismatch_px", num(m.mismatch_px)},
          {"mismatch_measured_px", num(m.mismatch_measured_px)}, {"settle_mean_ms", num(1e3 * m.settle_mean_s)},
          {"settle_max_ms", num(1e3 * m.settle_max_s)}, {"unsettled", m.unsettled}, {"usable_fraction", m.usable_fraction},
          {"pitch_um", num(p.pitch_um)}, {"pitch_error_pct", num(100.0 * (p.pitch_um - pitch_um) / pitch_um)}};
}

void write_frame_pngs(const std::string& prefix, const scan::Frame& f, const scan::Trajectory& t) {
  const std::string stem = prefix + "-frame" + std::to_string(f.m.frame);
  write_scan_png(stem + "-trace-cmd.png", f.trace_cmd, t, "trace, by commanded position");
  write_scan_png(stem + "-retrace-cmd.png", f.retrace_cmd, t, "retrace, by commanded position");
  write_scan_png(stem + "-trace-meas.png", f.trace_meas, t, "trace, by measured position");
  write_scan_png(stem + "-retrace-meas.png", f.retrace_meas, t, "retrace, by measured position");
}

int run_scan(ScanCommand& c, std::ostream& out, std::ostream& err) {
  return guarded("mrac scan", err, [&]() -> int {
    sim::SimConfig x = axis_x_of(c.config);
    // The run a raster is (loop::RunSpec), scanned as mrac-loop scans it (sim::scan_config).
    loop::RunSpec& r = x.experiment;
    r.reference = loop::ReferenceKind::kRaster;
    r.fr_hz = c.line_rate;
    r.amplitude_um = 0.5 * c.range;
    r.slow_range_um = c.slow_range;
    r.lines = c.lines;
    r.pixels = c.pixels;
    r.frames = c.frames;
    r.turnaround = c.turnaround;
    sim::ScanConfig cfg;
    try {
      r.slow = scan::parse_slow_mode(c.slow);
      cfg = sim::scan_config(x);
      if (c.no_coupling) cfg.stage.coupling = {};
      if (c.pitch >= 0.0) cfg.stage.surface->pitch_um = c.pitch;
      if (c.step_nm >= 0.0) cfg.stage.surface->step_um = 1e-3 * c.step_nm;
      twin::validate(*cfg.stage.surface);
      if (c.harmonics >= 0) cfg.axes[0].harmonics = c.harmonics;
      if (c.harmonic_rate >= 0.0) cfg.axes[0].harmonic_rate = c.harmonic_rate;
      cfg.delay_compensation = !c.no_delay_compensation;
      sim::validate(cfg);
    } catch (const std::invalid_argument& e) {
      throw InputError(e.what());
    }
    std::unique_ptr<scan::Trajectory> traj;
    try {
      traj = std::make_unique<scan::Trajectory>(cfg.trajectory);
    } catch (const std::invalid_argument& e) {
      throw InputError(e.what());
    }
    const std::size_t total = static_cast<std::size_t>(c.frames) * static_cast<std::size_t>(c.lines);
    std::unique_ptr<ProgressBar> bar;
    if (!c.no_progress) bar = std::make_unique<ProgressBar>("mrac scan");
    std::size_t done = 0;
    const auto t0 = std::chrono::steady_clock::now();
    std::ofstream csv;
    if (!c.csv.empty()) {
      csv.open(c.csv);
      if (!csv) throw InputError("--csv " + c.csv + ": cannot open the file for writing");
      csv << "k,t_s,axis,r_um,y_m_um,y_um,u_v\n" << std::setprecision(17);
    }
    const int n_axes = static_cast<int>(cfg.axes.size());
    const double fs = cfg.trajectory.fs;
    sim::ScanResult res;
    try {
      res = sim::scan(
          cfg, [&](const scan::LineMetrics&) { if (bar) bar->update(++done, total); },
          [&](std::uint64_t k, const loop::LoopSample* s) {
            if (!csv.is_open()) return;
            for (int a = 0; a < n_axes; ++a)
              csv << k << ',' << static_cast<double>(k) / fs << ',' << a << ',' << s[a].r << ',' << s[a].ym << ','
                  << s[a].y << ',' << s[a].u << '\n';
          });
    } catch (const std::invalid_argument& e) {
      throw InputError(e.what());
    }
    const double wall = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
    bar.reset();
    const double scan_s = static_cast<double>(traj->length()) / cfg.trajectory.fs;
    json j{{"scan",
            {{"line_rate_hz", c.line_rate}, {"range_um", c.range}, {"slow_range_um", c.slow_range}, {"lines", c.lines},
             {"pixels", c.pixels}, {"frames", c.frames}, {"turnaround", c.turnaround}, {"slow", c.slow},
             {"harmonics", cfg.axes[0].harmonics}, {"delay_compensation", cfg.delay_compensation}, {"samples", res.samples},
             {"trajectory_samples", traj->length()}, {"imager_lag", res.samples - traj->length()}, {"scan_s", scan_s}, {"wall_s", wall},
             {"usable_fraction", traj->usable_fraction()}, {"grating_pitch_um", cfg.stage.surface->pitch_um}}}};
    j["frames"] = json::array();
    for (const scan::Frame& f : res.frames) {
      j["frames"].push_back(frame_json(f.m, f.trace_meas, *traj, cfg.stage.surface->pitch_um));
      if (!c.png.empty()) write_frame_pngs(c.png, f, *traj);
    }
    j["axes"] = axes_json(res);
    const int code = fault_of(res, "mrac scan", j, err);
    if (c.json) {
      out << j.dump(2) << "\n";
    } else {
      out << "scan " << c.lines << " x " << c.pixels << " at " << c.line_rate << " Hz over " << c.range << " x "
          << c.slow_range << " um: " << res.samples << " samples, " << scan_s << " s of scan in " << wall << " s\n";
      for (const auto& f : j["frames"])
        out << "  frame " << f["frame"] << ": fast-axis RMS error " << f["rms_err_um"] << " um (" << f["rms_err_pct"]
            << " % of the range), max " << f["max_err_um"] << " um; trace/retrace mismatch " << f["mismatch_px"]
            << " px (measured positions " << f["mismatch_measured_px"] << " px); slow settling " << f["settle_mean_ms"] << " ms (max " << f["settle_max_ms"] << ", "
            << f["unsettled"] << " unsettled); pitch " << f["pitch_um"] << " um (" << f["pitch_error_pct"]
            << " %); usable " << f["usable_fraction"] << "\n";
    }
    return code;
  });
}

int run_move(MoveCommand& c, std::ostream& out, std::ostream& err) {
  return guarded("mrac move", err, [&]() -> int {
    sim::SimConfig x = axis_x_of(c.config);
    if (c.axis != "x" && c.axis != "y" && c.axis != "z") throw InputError("--axis = '" + c.axis + "': one of x, y, z");
    if (c.axis == "z" && x.stage.axes < 3)
      throw InputError("--axis = z: the stage has " + std::to_string(x.stage.axes) + " axes (stage.axes = " +
                       std::to_string(x.stage.axes) + " in the configuration)");
    if (!(std::isfinite(c.distance) && c.distance != 0.0)) throw InputError("--distance = " + std::to_string(c.distance) + ": a move needs a distance (um, not 0)");
    if (!(c.band_pct > 0.0 && c.band_pct <= 50.0)) throw InputError("--band = " + std::to_string(c.band_pct) + " %: out of range (0, 50]");
    if (!(c.hold_ms >= 1.0 && c.hold_ms <= 10000.0)) throw InputError("--hold = " + std::to_string(c.hold_ms) + " ms: out of range [1, 10000]");
    const int ax = c.axis == "x" ? 0 : c.axis == "y" ? 1 : 2;
    sim::ScanConfig cfg;
    scan::Move profile;
    try {
      const scan::MoveLimits lim = c.step ? sim::kStepLimits : scan::MoveLimits{c.velocity, c.acceleration, c.jerk};
      cfg = sim::axis_move(x, ax, c.distance, lim, 1e-3 * c.hold_ms);
      profile = scan::Move(0.0, c.distance, lim);
    } catch (const std::invalid_argument& e) {
      throw InputError(e.what());
    }
    const scan::Trajectory traj(cfg.trajectory);
    const int n_axes = static_cast<int>(cfg.axes.size());
    std::vector<double> r, ym, y, other;  // other: the largest |y| of the axes that hold
    sim::ScanResult res;
    try {
      res = sim::scan(cfg, {}, [&](std::uint64_t, const loop::LoopSample* s) {
        r.push_back(s[ax].r);
        ym.push_back(s[ax].ym);
        y.push_back(s[ax].y);
        double o = 0.0;
        for (int a = 0; a < n_axes; ++a)
          if (a != ax) o = std::max(o, std::abs(s[a].y));
        other.push_back(o);
      });
    } catch (const std::invalid_argument& e) {
      throw InputError(e.what());
    }
    const double fs = cfg.trajectory.fs, band = 1e-2 * c.band_pct * std::abs(c.distance);
    const std::size_t k0 = traj.lead_in();
    double overshoot = 0.0, coupled = 0.0;
    for (std::size_t k = k0; k < y.size(); ++k) {
      overshoot = std::max(overshoot, (y[k] - c.distance) * (c.distance > 0 ? 1.0 : -1.0));
      coupled = std::max(coupled, std::abs(other[k]));
    }
    json j{{"move",
            {{"axis", c.axis}, {"distance_um", c.distance}, {"step", c.step}, {"band_pct", c.band_pct},
             {"profile_s", c.step ? 0.0 : profile.duration()}, {"samples", res.samples}}},
           {"settle_ms",
            {{"reference", num(1e3 * scan::settle_time_s(r, k0, c.distance, band, fs))},
             {"reference_model", num(1e3 * scan::settle_time_s(ym, k0, c.distance, band, fs))},
             {"stage", num(1e3 * scan::settle_time_s(y, k0, c.distance, band, fs))}}},
           {"overshoot_um", std::max(0.0, overshoot)},
           {"other_axis_max_um", coupled}};
    const int code = fault_of(res, "mrac move", j, err);
    if (c.json) {
      out << j.dump(2) << "\n";
    } else {
      const auto& st = j["settle_ms"];
      auto f = [](const json& v) {
        if (!v.is_number()) return std::string("never (within the hold)");
        char b[32];
        std::snprintf(b, sizeof b, "%.3g", v.get<double>());
        return std::string(b);
      };
      out << "move of axis " << c.axis << " by " << c.distance << " um (" << (c.step ? "a step" : "jerk-limited") << "): settles to +-"
          << c.band_pct << " % in " << f(st["stage"]) << " ms (the reference model in " << f(st["reference_model"])
          << " ms, the profile in " << f(st["reference"]) << " ms); overshoot " << f(1e3 * j["overshoot_um"].get<double>())
          << " nm; the other axes moved up to " << f(1e3 * j["other_axis_max_um"].get<double>()) << " nm\n";
    }
    return code;
  });
}

}  // namespace nanomrac::cli
