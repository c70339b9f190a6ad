#include "design_command.hpp"

#include <cmath>
#include <cstdio>
#include <unistd.h>
#include <fstream>
#include <iomanip>
#include <iostream>
#include <numbers>
#include <sstream>

#include <nlohmann/json.hpp>

#include "control/grid_search.hpp"
#include "control/loop_analysis.hpp"
#include "control/mrc_design.hpp"
#include "gnuplot.hpp"
#include "terminal.hpp"

namespace nanomrac::cli {

namespace {
constexpr double kTwoPi = 2.0 * std::numbers::pi;
using nlohmann::json;


control::GridAxis parse_axis(const std::string& flag, const std::string& text) {
  control::GridAxis a;
  char c1 = 0, c2 = 0;
  std::istringstream is(text);
  if (!(is >> a.lo_hz >> c1 >> a.hi_hz >> c2 >> a.step_hz) || c1 != ':' || c2 != ':' || !is.eof())
    throw InputError(flag + " = '" + text + "': expected LO:HI:STEP in Hz, e.g. 300:1500:100");
  return a;
}

void print_summary(std::ostream& out, const DesignInputs& in, const design::DesignAnalysis& a) {
  const auto& t = a.design.theta;
  const auto& r = a.report;
  out << std::setprecision(6);
  out << "MRC design (Eielsen & Gravdahl, Sections III-B, IV-A)\n";
  out << "  stage      b0 = " << in.plant.b0 << " um/(s^2 V), a1 = " << in.plant.a1 << " 1/s, a0 = " << in.plant.a0
      << " 1/s^2  (b0/a0 = " << in.plant.dc_gain() << " um/V, f0 = " << in.plant.f0_hz()
      << " Hz, zeta = " << in.plant.zeta() << ")\n";
  out << "  tuning     fc = " << in.fc_hz << " Hz, fm = " << in.fm_hz << " Hz, fl = " << in.fl_hz
      << " Hz, fs = " << in.fs_hz << " Hz\n";
  out << "  theta_c    (alpha = [s^5 ... 1])\n";
  out << "    theta1 =";
  for (double v : t.theta1) out << " " << v;
  out << "\n    theta2 =";
  for (double v : t.theta2) out << " " << v;
  out << "\n    theta3 = " << t.theta3 << ", c0 = " << t.c0 << "\n";
  out << "  Sylvester  13x13 in s/" << a.design.omega_n << ": residual " << a.design.residual << ", cond "
      << a.design.condition << "\n";
  out << "  S          -3 dB bandwidth "
      << (r.s_bandwidth_hz ? std::to_string(*r.s_bandwidth_hz) + " Hz" : std::string("none")) << ", ||S||inf "
      << r.s_peak.value << " (" << 20.0 * std::log10(r.s_peak.value) << " dB) at " << r.s_peak.f_hz << " Hz\n";
  out << "  T          -3 dB bandwidth "
      << (r.t_bandwidth_hz ? std::to_string(*r.t_bandwidth_hz) + " Hz" : std::string("none"))
      << ", max |T - Wm|/|Wm| = " << r.max_relative_deviation_from_wm << " (1 Hz - 20 kHz)\n";
  out << "  loop       " << (r.stable ? "stable" : "UNSTABLE") << " (" << r.closed_loop_poles.size()
      << " closed-loop poles)\n";
  out << "  eq. (10)   ||F Wm delta_m||inf = " << r.robustness.value << " at " << r.robustness.f_hz << " Hz: "
      << (r.robustness_satisfied ? "satisfied" : "NOT satisfied") << " (gain range [" << 1.0 - in.gain_decrease
      << ", " << 1.0 + in.gain_increase << "]" << (in.payload_change ? ", payload change" : "") << ")\n";
  out << "             with "
      << (control::is_table1_case(in.plant) ? "the payload change (the other Table I case)"
                                           : "the Table I payload change scaled to this stage (b0, a1, a0 x and / "
                                             "2.33/1.97, 131/127, 21.9/18.1)")
      << " in delta_m: " << a.payload_report.robustness.value << " at "
      << a.payload_report.robustness.f_hz << " Hz ("
      << (a.payload_report.robustness_satisfied ? "satisfied" : "not satisfied: the case for adaptation") << ")\n";
}

double unwrap(double prev_deg, double deg) {
  while (deg - prev_deg > 180.0) deg -= 360.0;
  while (deg - prev_deg < -180.0) deg += 360.0;
  return deg;
}

void write_bode(const std::string& path, const design::DesignAnalysis& a, double f_hi) {
  std::ofstream f(path);
  if (!f) throw InputError("--bode " + path + ": cannot open the file for writing");
  f << "f_hz,T_mag,T_mag_db,T_phase_deg,S_mag,S_mag_db,S_phase_deg,Wm_mag,Wm_mag_db,Wm_phase_deg\n";
  f << std::setprecision(10);
  double pt = 0, ps = 0, pw = 0;
  bool first = true;
  for (double hz : control::log_space(0.1, f_hi, 1500)) {
    const control::Complex s(0.0, kTwoPi * hz);
    const control::Complex T = a.loop.T(s), S = a.loop.S(s), W = a.loop.Wm(s);
    const double dt = std::arg(T) * 180.0 / std::numbers::pi, ds = std::arg(S) * 180.0 / std::numbers::pi,
                 dw = std::arg(W) * 180.0 / std::numbers::pi;
    pt = first ? dt : unwrap(pt, dt);
    ps = first ? ds : unwrap(ps, ds);
    pw = first ? dw : unwrap(pw, dw);
    first = false;
    f << hz << ',' << std::abs(T) << ',' << 20 * std::log10(std::abs(T)) << ',' << pt << ',' << std::abs(S) << ','
      << 20 * std::log10(std::abs(S)) << ',' << ps << ',' << std::abs(W) << ',' << 20 * std::log10(std::abs(W))
      << ',' << pw << '\n';
  }
  if (!f) throw std::runtime_error("--bode " + path + ": write failed");
}

void write_plot(const std::string& png, const design::DesignAnalysis& a, const DesignInputs& in) {
  const TempFile data("mrac-bode");
  const std::string& tmp = data.path();
  write_bode(tmp, a, in.fs_hz / 2.0);
  std::ostringstream s;
  s << "set terminal pngcairo size 900,700 font 'Sans,10'\n"
    << "set output " << gnuplot_quote(png) << "\n"
    << "set datafile separator ','\nset key autotitle columnhead\nset logscale x\nset grid\n"
    << "set xrange [1:" << in.fs_hz / 2.0 << "]\n"
    << "set multiplot layout 2,1 title 'Nominal T(s) and S(s): fc = " << in.fc_hz << " Hz, fm = " << in.fm_hz
    << " Hz, fl = " << in.fl_hz << " Hz'\n"
    << "set ylabel 'magnitude (dB)'\nset yrange [-80:20]\n"
    << "plot " << gnuplot_quote(tmp) << " using 1:3 with lines lw 2 title 'T', '' using 1:6 with lines lw 2 title 'S', "
    << "'' using 1:9 with lines dt 2 title 'W_m'\n"
    << "set ylabel 'phase (deg)'\nset xlabel 'frequency (Hz)'\nset autoscale y\n"
    << "plot " << gnuplot_quote(tmp) << " using 1:4 with lines lw 2 title 'T', '' using 1:7 with lines lw 2 title 'S', "
    << "'' using 1:10 with lines dt 2 title 'W_m'\n"
    << "unset multiplot\n";
  run_gnuplot(s.str());
}

int run_grid(DesignCommand& cmd, std::ostream& out) {
  control::GridSpec g;
  g.fs = cmd.in.fs_hz;
  g.fm = parse_axis("--grid-fm", cmd.grid_fm);
  g.fc = parse_axis("--grid-fc", cmd.grid_fc);
  if (!cmd.grid_fl.empty()) {
    g.fl = parse_axis("--grid-fl", cmd.grid_fl);
    g.tie_fm_fl = false;
  }
  // The paper's search (Section IV-A) is over both Table I cases, the two configurations
  // the adaptive loop re-maps between; for any other stage only that stage is known.
  const bool table1 = control::is_table1_case(cmd.in.plant);
  if (!table1) g.nominals = {cmd.in.plant};
  g.uncertainty = cmd.in.uncertainty();
  std::ostringstream stage;
  stage << std::setprecision(6) << "the given stage (b0 = " << cmd.in.plant.b0 << ", a1 = " << cmd.in.plant.a1
        << ", a0 = " << cmd.in.plant.a0 << ")";
  const std::string nominals = table1 ? "both Table I cases" : stage.str();
  try {
    control::validate(g);
  } catch (const std::invalid_argument& e) {
    throw InputError(e.what());
  }
  ProgressBar bar("grid search");
  const control::GridResult r = control::grid_search(g, [&](std::size_t d, std::size_t t) { bar.update(d, t); });
  json j;
  j["evaluated"] = r.evaluated;
  j["feasible"] = r.feasible;
  j["tied_fm_fl"] = g.tie_fm_fl;
  json nom = json::array();
  for (const auto& p : g.nominals) nom.push_back({{"b0", p.b0}, {"a1", p.a1}, {"a0", p.a0}});
  j["nominals"] = nom;
  j["criterion"] = "feasible: eq. (10) and stability for " + nominals + "; per (fm, fl" +
                   (g.tie_fm_fl ? " = fm" : "") +
                   ") the fc of lowest worst-case ||S||inf; choice: highest worst-case S bandwidth";
  json pairs = json::array();
  for (const auto& c : r.per_pair)
    pairs.push_back({{"fm_hz", c.fm_hz}, {"fl_hz", c.fl_hz}, {"fc_hz", c.fc_hz}, {"margin", c.margin},
                     {"s_peak", c.s_peak}, {"s_bandwidth_hz", c.s_bandwidth_hz}});
  j["feasible_per_pair"] = pairs;
  if (r.best)
    j["choice"] = {{"fm_hz", r.best->fm_hz}, {"fl_hz", r.best->fl_hz}, {"fc_hz", r.best->fc_hz},
                   {"margin", r.best->margin}, {"s_peak", r.best->s_peak},
                   {"s_bandwidth_hz", r.best->s_bandwidth_hz}};
  else
    j["choice"] = nullptr;
  if (cmd.json) {
    out << j.dump(2) << "\n";
  } else {
    out << "Grid search (Section IV-A): " << r.evaluated << " triples, " << r.feasible << " feasible for " << nominals
        << "\n";
    out << "  criterion: " << j["criterion"].get<std::string>() << "\n";
    for (const auto& c : r.per_pair)
      out << "  fm " << c.fm_hz << "  fl " << c.fl_hz << "  fc " << c.fc_hz << "  margin " << c.margin << "  ||S||inf "
          << c.s_peak << "  S bandwidth " << c.s_bandwidth_hz << " Hz\n";
    if (r.best)
      out << "choice: fm = " << r.best->fm_hz << " Hz, fl = " << r.best->fl_hz << " Hz, fc = " << r.best->fc_hz
          << " Hz" << (table1 ? " (paper, Table II: 900, 900, 1100)" : "") << "\n";
    else
      out << "choice: none — no triple satisfies eq. (10) for " << nominals << "\n";
  }
  return 0;
}

}  // namespace

void add_design_command(CLI::App& app, DesignCommand& cmd) {
  CLI::App* d = app.add_subcommand("design", "MRC design, nominal loop analysis and the Section IV-A grid search");
  cmd.sub = d;
  d->add_option("--b0", cmd.b0, "stage gain b0 (um/(s^2 V)); default 1.97e6 (Table I case 1)");
  d->add_option("--a1", cmd.a1, "stage damping a1 (1/s); default 127");
  d->add_option("--a0", cmd.a0, "stage stiffness a0 (1/s^2); default 18.1e6");
  d->add_option("--fc", cmd.fc, "AA/reconstruction filter cut-off (Hz); default 1100 (Table II)");
  d->add_option("--fm", cmd.fm, "reference model Wm cut-off (Hz); default 900");
  d->add_option("--fl", cmd.fl, "Lambda root radius (Hz); default 900");
  d->add_option("--fs", cmd.fs, "sampling rate (Hz); default 40000");
  d->add_option("--gain-increase", cmd.gain_increase, "actuator-gain increase covered by delta_m; default 0.9 (Fig. 4)");
  d->add_option("--gain-decrease", cmd.gain_decrease, "actuator-gain decrease covered by delta_m; default 0");
  d->add_flag("--payload-uncertainty", cmd.payload_change,
              "also cover the payload change in delta_m (a Table I stage: the other case; any other: the Table I "
              "change scaled to it)");
  d->add_option("--config", cmd.config, "YAML file with plant/design/uncertainty sections (flags override it)");
  d->add_option("--from", cmd.from, "mrac ident's result (its plant.yaml or ident.json): the fitted plant and its fc")
      ->excludes(d->get_option("--config"));
  d->add_flag("--json", cmd.json, "print one JSON object");
  d->add_option("--bode", cmd.bode_csv, "write T, S, Wm frequency responses to this CSV file");
  d->add_option("--plot", cmd.plot_png, "write a Fig. 7 style plot of T and S to this PNG file (gnuplot)");
  d->add_flag("--grid", cmd.grid,
              "run the Section IV-A grid search and print its choice (for both Table I cases, or the stage given)");
  d->add_option("--grid-fm", cmd.grid_fm, "grid axis for fm, LO:HI:STEP in Hz")->capture_default_str();
  d->add_option("--grid-fl", cmd.grid_fl, "grid axis for fl (default: fl = fm)");
  d->add_option("--grid-fc", cmd.grid_fc, "grid axis for fc, LO:HI:STEP in Hz")->capture_default_str();
}

int run_design(DesignCommand& cmd, std::ostream& out, std::ostream& err) {
  return guarded("mrac design", err, [&]() -> int {
    DesignInputs& in = cmd.in;
    if (!cmd.config.empty()) load_design_yaml(cmd.config, in);
    if (!cmd.from.empty()) load_ident_result(cmd.from, in);
    auto given = [&](const char* name) { return cmd.sub->count(name) > 0; };
    if (given("--b0")) in.plant.b0 = cmd.b0;
    if (given("--a1")) in.plant.a1 = cmd.a1;
    if (given("--a0")) in.plant.a0 = cmd.a0;
    if (given("--fc")) in.fc_hz = cmd.fc;
    if (given("--fm")) in.fm_hz = cmd.fm;
    if (given("--fl")) in.fl_hz = cmd.fl;
    if (given("--fs")) in.fs_hz = cmd.fs;
    if (given("--gain-increase")) in.gain_increase = cmd.gain_increase;
    if (given("--gain-decrease")) in.gain_decrease = cmd.gain_decrease;
    if (given("--payload-uncertainty")) in.payload_change = cmd.payload_change;
    cli::validate(in);
    if (cmd.grid) return run_grid(cmd, out);

    design::DesignAnalysis a = [&] {
      try {
        return design::analyse(in);
      } catch (const std::invalid_argument& e) {
        throw InputError(e.what());
      }
    }();
    if (!a.report.stable) {
      std::ostringstream m;
      m << "the nominal loop of this design is unstable (allowed: all closed-loop poles with Re < 0); poles:";
      for (const auto& p : a.report.closed_loop_poles)
        if (p.real() >= 0.0) m << " " << p.real() << (p.imag() >= 0 ? "+" : "") << p.imag() << "j";
      throw InputError(m.str());
    }
    if (!cmd.bode_csv.empty()) write_bode(cmd.bode_csv, a, in.fs_hz / 2.0);
    if (!cmd.plot_png.empty()) write_plot(cmd.plot_png, a, in);
    if (cmd.json) out << design::to_json(in, a).dump(2) << "\n";
    else print_summary(out, in, a);
    return 0;
  });
}

}  // namespace nanomrac::cli
