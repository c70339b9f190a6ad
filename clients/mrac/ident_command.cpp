#include "ident_command.hpp"

#include <cerrno>
#include <chrono>
#include <cmath>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <iomanip>
#include <limits>
#include <sstream>

#include <nlohmann/json.hpp>

#include "config/service_config.hpp"
#include "design_config.hpp"
#include "gnuplot.hpp"
#include "sim/ident.hpp"
#include "terminal.hpp"

namespace nanomrac::cli {
namespace {

using nlohmann::json;
namespace fs = std::filesystem;
constexpr double kPi = 3.14159265358979323846;

json est(const ident::Estimate& e) { return {{"value", e.value}, {"sigma", e.sigma}}; }


double db(std::complex<double> h) { return 20.0 * std::log10(std::abs(h)); }

sim::IdentConfig ident_config(IdentCommand& c) {
  sim::IdentConfig ic;
  try {
    const bool from_file = !c.config.empty();
    if (from_file) {
      const config::ServiceConfig sc = config::load_service_config(c.config);
      ic.sim = sim::from_config(sc, sc.run);
    }
    if (!from_file || c.sub->count("--plant")) {
      if (c.plant == "ideal") ic.sim.twin.mode = twin::TwinParams::Mode::kIdeal;
      else if (c.plant == "twin") ic.sim.twin.mode = twin::TwinParams::Mode::kTwin;
      else throw std::invalid_argument("--plant = '" + c.plant + "' is unknown (allowed: ideal, twin)");
    }
    ident::ExcitationSpec& x = ic.excitation;
    x.kind = ident::parse_excitation_kind(c.excitation);
    x.amplitude = c.amplitude > 0.0 ? c.amplitude : c.closed_loop ? 0.2 : 2.0;
    if (c.sub->count("--amplitude") && !(c.amplitude > 0.0))
      throw std::invalid_argument("--amplitude = " + control::format_number(c.amplitude) + " must be > 0");
    x.offset = c.offset;
    x.f_lo_hz = c.f_lo;
    x.f_hi_hz = c.f_hi;
    x.period = c.period;
    x.periods = c.periods;
    x.settle_periods = c.settle_periods;
    x.lines = c.lines;
    x.cycles = c.cycles;
    x.settle_s = c.settle;
    x.seed = parse_u64("--noise-seed", c.noise_seed);
    ic.closed_loop = c.closed_loop;
    ic.payload = c.payload;
    ic.fit.max_modes = c.modes;
    ic.fit.fit_fc = c.fit_fc;
    ic.fit.fc_hz = 0.0;  // the design's
    ic.fit.fs = 0.0;
    ic.fit.f_lo_hz = c.fit_lo;
    ic.fit.f_hi_hz = c.fit_hi > 0.0 ? c.fit_hi : 1e300;
    if (c.modes < 0 || c.modes > 4) throw std::invalid_argument("--modes = " + std::to_string(c.modes) + " is out of range [0, 4]");
    ident::ExcitationSpec checked = x;
    checked.fs = ic.sim.estimator.spec.fs;
    ident::validate(checked);
    sim::validate(ic.sim);
    twin::validate(sim::twin_params(ic.sim));
  } catch (const std::invalid_argument& e) {
    throw InputError(e.what());
  }
  return ic;
}

json excitation_json(const ident::Excitation& x, bool closed_loop) {
  const auto& s = x.spec;
  json j{{"kind", ident::to_string(s.kind)}, {"amplitude", s.amplitude}, {"offset", s.offset},
         {"unit", closed_loop ? "um (the reference)" : "V (the DAC, at the amplifier's output)"},
         {"f_lo_hz", s.f_lo_hz}, {"f_hi_hz", s.f_hi_hz}, {"samples", x.x.size()}, {"duration_s", x.duration_s()}};
  if (s.kind == ident::ExcitationKind::kSine) {
    j["frequencies"] = x.steps.size();
    j["cycles"] = s.cycles;
    j["settle_s"] = s.settle_s;
  } else {
    j["period_samples"] = x.period;
    j["periods"] = s.periods;
    j["settle_periods"] = s.settle_periods;
    if (s.kind == ident::ExcitationKind::kPrbs) j["chip_samples"] = x.chip;
    if (s.kind == ident::ExcitationKind::kMultisine) j["lines"] = s.lines;
    if (s.kind == ident::ExcitationKind::kNoise) j["seed"] = s.seed;
  }
  return j;
}

json fit_json(const ident::FitResult& f) {
  json modes = json::array();
  for (const auto& m : f.modes) modes.push_back({{"f_hz", est(m.f_hz)}, {"zeta", est(m.zeta)}, {"gain_um_per_v", est(m.gain_um_per_v)}});
  return {{"b0", est(f.b0)}, {"a1", est(f.a1)}, {"a0", est(f.a0)}, {"f0_hz", est(f.f0_hz)}, {"zeta", est(f.zeta)},
          {"dc_gain_um_per_v", est(f.dc_gain)}, {"fc_hz", f.fc_hz ? est(*f.fc_hz) : json(nullptr)},
          {"fc_used_hz", f.model.fc_hz}, {"modes", modes}, {"lines", f.lines}, {"iterations", f.iterations},
          {"rms_db", f.rms_db}, {"rms_deg", f.rms_deg}, {"max_db", f.max_db}, {"max_deg", f.max_deg}};
}

struct Against {
  double db = 0.0, deg = 0.0;
  int lines = 0;
};
Against against_twin(const sim::IdentConfig& c, const sim::IdentResult& r, double f_max, double min_coherence) {
  Against a;
  const twin::TwinParams tp = sim::twin_params(c.sim);
  for (std::size_t j = 0; j < r.response.f_hz.size(); ++j) {
    if (r.response.f_hz[j] > f_max || r.response.coherence[j] < min_coherence) continue;
    const auto q = r.response.h[j] / sim::twin_linear_response(tp, c.payload, r.response.f_hz[j]);
    a.db = std::max(a.db, std::abs(db(q)));
    a.deg = std::max(a.deg, std::abs(std::arg(q) * 180.0 / kPi));
    ++a.lines;
  }
  return a;
}

void write_files(const std::string& dir, const sim::IdentConfig& c, const sim::IdentResult& r, const json& j) {
  std::error_code ec;
  fs::create_directories(dir, ec);
  if (ec) throw InputError("--out " + dir + ": " + ec.message());
  const twin::TwinParams tp = sim::twin_params(c.sim);
  const auto& fr = r.response;
  std::vector<std::complex<double>> model, twin_h;
  for (double f : fr.f_hz) {
    model.push_back(ident::model_response(r.fit.model, f));
    twin_h.push_back(sim::twin_linear_response(tp, c.payload, f));
  }
  const auto pm = unwrapped_deg(fr.h), pf = unwrapped_deg(model), pt = unwrapped_deg(twin_h);
  {
    std::ofstream f(dir + "/response.csv");
    if (!f) throw InputError("--out " + dir + ": cannot write response.csv");
    f << "f_hz,mag_db,phase_deg,coherence,re_um_per_v,im_um_per_v,fit_mag_db,fit_phase_deg,twin_mag_db,twin_phase_deg\n"
      << std::setprecision(10);
    for (std::size_t i = 0; i < fr.f_hz.size(); ++i)
      f << fr.f_hz[i] << ',' << db(fr.h[i]) << ',' << pm[i] << ',' << fr.coherence[i] << ',' << fr.h[i].real() << ','
        << fr.h[i].imag() << ',' << db(model[i]) << ',' << pf[i] << ',' << db(twin_h[i]) << ',' << pt[i] << '\n';
    if (!f) throw std::runtime_error("--out " + dir + ": write failed (response.csv)");
  }
  {
    std::ofstream f(dir + "/ident.json");
    f << j.dump(2) << "\n";
    if (!f) throw std::runtime_error("--out " + dir + ": write failed (ident.json)");
  }
  {
    std::ostringstream what;
    what << ident::to_string(r.excitation.spec.kind) << " at " << r.excitation.spec.amplitude
         << (c.closed_loop ? " um, closed loop" : " V, open loop") << ", " << r.fit.lines << " lines in ["
         << r.excitation.spec.f_lo_hz << ", " << r.excitation.spec.f_hi_hz << "] Hz";
    write_plant_yaml(dir + "/plant.yaml", r.fit, what.str());
  }
  // The fit and the twin's model on a fine grid over the measured band (the lines may be few).
  const std::string model_csv = dir + "/model.csv";
  {
    const double lo = fr.f_hz.front(), hi = fr.f_hz.back();
    std::vector<double> grid;
    std::vector<std::complex<double>> gm, gt;
    for (int i = 0; i < 800; ++i) {
      grid.push_back(lo * std::pow(hi / lo, i / 799.0));
      gm.push_back(ident::model_response(r.fit.model, grid.back()));
      gt.push_back(sim::twin_linear_response(tp, c.payload, grid.back()));
    }
    const auto qm = unwrapped_deg(gm), qt = unwrapped_deg(gt);
    std::ofstream f(model_csv);
    f << "f_hz,fit_mag_db,fit_phase_deg,twin_mag_db,twin_phase_deg\n" << std::setprecision(10);
    for (std::size_t i = 0; i < grid.size(); ++i) f << grid[i] << ',' << db(gm[i]) << ',' << qm[i] << ',' << db(gt[i]) << ',' << qt[i] << '\n';
    f.close();
    if (!f) throw std::runtime_error("--out " + dir + ": write failed (model.csv)");
  }
  const std::string csv = dir + "/response.csv";
  std::ostringstream s;
  s << "set terminal pngcairo size 900,900 font 'Sans,10'\nset grid\nset datafile separator ','\nset logscale x\n"
    << "set output " << gnuplot_quote(dir + "/response.png") << "\n"
    << "set multiplot layout 3,1 title 'Measured frequency response (" << ident::to_string(r.excitation.spec.kind) << ", "
    << r.excitation.spec.amplitude << (c.closed_loop ? " um, closed loop" : " V, open loop")
    << ") and the fitted model (1): f0 = " << std::setprecision(5) << r.fit.f0_hz.value << " Hz'\n"
    << "set xrange [" << fr.f_hz.front() << ":" << fr.f_hz.back() << "]\n"
    << "set ylabel 'magnitude (dB um/V)'\nplot " << gnuplot_quote(csv) << " using 1:2 every ::1 with points pt 7 ps 0.5 title 'measured', "
    << gnuplot_quote(model_csv) << " using 1:2 every ::1 with lines lw 2 title 'fit', '' using 1:4 every ::1 with lines dt 2 lc rgb 'black' title 'the twin (linear)'\n"
    << "set ylabel 'phase (deg)'\nplot " << gnuplot_quote(csv) << " using 1:3 every ::1 with points pt 7 ps 0.5 title 'measured', "
    << gnuplot_quote(model_csv) << " using 1:3 every ::1 with lines lw 2 title 'fit', '' using 1:5 every ::1 with lines dt 2 lc rgb 'black' title 'the twin (linear)'\n"
    << "set ylabel 'coherence'\nset yrange [0:1.05]\nset xlabel 'frequency (Hz)'\nplot " << gnuplot_quote(csv)
    << " using 1:4 every ::1 with points pt 7 ps 0.4 title 'gamma^2'\nunset multiplot\n";
  run_gnuplot(s.str());
}

int run_sweep(IdentCommand& c, const sim::IdentConfig& ic, std::ostream& out) {
  const auto amplitudes = parse_sweep_amplitudes(c.sweep);
  std::vector<sim::GainPoint> points;
  try {
    points = sim::gain_sweep(ic, amplitudes, c.sweep_frequency, c.sweep_cycles, c.sweep_settle);
  } catch (const std::invalid_argument& e) {
    throw InputError(e.what());
  }
  const twin::TwinParams tp = sim::twin_params(ic.sim);
  const twin::PiezoHysteresis h(tp.hysteresis, 1.0 / tp.fs_hz);
  const bool twin = tp.mode == twin::TwinParams::Mode::kTwin;
  json j{{"frequency_hz", c.sweep_frequency}, {"cycles", c.sweep_cycles}, {"points", json::array()}};
  for (const auto& p : points) {
    json q{{"amplitude_v", p.amplitude_v}, {"gain_um_per_v", p.gain_um_per_v}, {"relative_change", p.relative_change},
           {"coherence", p.coherence}};
    if (twin) q["twin_describing_gain_change"] = h.describing_gain(p.amplitude_v) / h.describing_gain(points.front().amplitude_v) - 1.0;
    j["points"].push_back(q);
  }
  if (!c.out.empty()) {
    std::error_code ec;
    fs::create_directories(c.out, ec);
    if (ec) throw InputError("--out " + c.out + ": " + ec.message());
    std::ofstream f(c.out + "/sweep.csv");
    f << "amplitude_v,gain_um_per_v,relative_change_pct,coherence\n" << std::setprecision(10);
    for (const auto& p : points) f << p.amplitude_v << ',' << p.gain_um_per_v << ',' << 100 * p.relative_change << ',' << p.coherence << '\n';
    f.close();
    if (!f) throw std::runtime_error("--out " + c.out + ": write failed (sweep.csv)");
    std::ostringstream s;
    s << "set terminal pngcairo size 800,500 font 'Sans,10'\nset grid\nset datafile separator ','\nset logscale x\n"
      << "set output " << gnuplot_quote(c.out + "/sweep.png") << "\n"
      << "set title 'Relative change of the low-frequency gain b0/a0 against the amplitude (" << c.sweep_frequency << " Hz sine; Fig. 4)'\n"
      << "set xlabel 'amplitude (V)'\nset ylabel 'relative change (%)'\nplot " << gnuplot_quote(c.out + "/sweep.csv")
      << " using 1:3 every ::1 with linespoints lw 2 pt 7 title 'measured'\n";
    run_gnuplot(s.str());
    j["files"] = {c.out + "/sweep.csv", c.out + "/sweep.png"};
  }
  if (c.json) {
    out << j.dump(2) << "\n";
  } else {
    out << "mrac ident --sweep: the gain at " << c.sweep_frequency << " Hz against the amplitude (open loop, "
        << (twin ? "the twin" : "the ideal twin") << ")\n"
        << "  amplitude (V)   gain (um/V)   change   coherence\n";
    for (const auto& p : points)
      out << "  " << std::setw(13) << p.amplitude_v << std::setw(14) << std::setprecision(6) << p.gain_um_per_v << std::setw(8)
          << std::setprecision(3) << std::fixed << 100 * p.relative_change << " %" << std::setw(11) << std::setprecision(5)
          << p.coherence << std::defaultfloat << "\n";
    if (!c.out.empty()) out << "  wrote " << c.out << "/sweep.csv, " << c.out << "/sweep.png\n";
  }
  return 0;
}

}  // namespace

std::vector<double> parse_sweep_amplitudes(const std::string& s) {
  std::vector<double> a;
  std::stringstream in(s);
  std::string item;
  while (std::getline(in, item, ',')) {
    char* end = nullptr;
    const double v = std::strtod(item.c_str(), &end);
    if (item.empty() || end != item.c_str() + item.size() || !std::isfinite(v) || v <= 0.0 || v > 200.0)
      throw InputError("--sweep: '" + item + "' is not an amplitude in (0, 200] V");
    a.push_back(v);
  }
  if (a.size() < 2) throw InputError("--sweep '" + s + "': at least two amplitudes, ascending (V), e.g. 0.1,1,10,100");
  return a;
}

std::vector<double> unwrapped_deg(const std::vector<std::complex<double>>& h) {
  std::vector<double> p;
  double last = 0.0, turns = 0.0;
  for (std::size_t i = 0; i < h.size(); ++i) {
    const double a = std::arg(h[i]) * 180.0 / kPi;
    if (i > 0) {
      if (a + turns - last > 180.0) turns -= 360.0;
      if (a + turns - last < -180.0) turns += 360.0;
    }
    last = a + turns;
    p.push_back(last);
  }
  return p;
}

void write_plant_yaml(const std::string& path, const ident::FitResult& fit, const std::string& what) {
  std::ofstream f(path);
  f << std::setprecision(8) << "# mrac ident: " << what << "\n"
    << "# b0 = " << fit.b0.value << " +- " << fit.b0.sigma << ", a1 = " << fit.a1.value << " +- " << fit.a1.sigma
    << ", a0 = " << fit.a0.value << " +- " << fit.a0.sigma << " (one sigma)\n"
    << "# f0 = " << fit.f0_hz.value << " Hz, zeta = " << fit.zeta.value << ", b0/a0 = " << fit.dc_gain.value << " um/V\n"
    << "plant: {b0: " << fit.b0.value << ", a1: " << fit.a1.value << ", a0: " << fit.a0.value << "}\n"
    << "design: {fc: " << fit.model.fc_hz << ", fs: " << fit.model.fs << "}"
    << (fit.fc_hz ? "  # fc fitted" : "  # fc as configured (not fitted)") << "\n";
  f.close();
  if (!f) throw std::runtime_error(path + ": write failed");
}

void add_ident_command(CLI::App& app, IdentCommand& c) {
  CLI::App* s = app.add_subcommand("ident", "measure the stage's frequency response on the digital twin and fit the model (1)");
  c.sub = s;
  s->add_option("--excitation", c.excitation, "noise | chirp | prbs | multisine | sine (stepped)")->capture_default_str();
  s->add_option("--amplitude", c.amplitude, "the excitation's peak: V of the DAC (open loop; default 2) or um of the reference (closed loop; default 0.2)");
  s->add_option("--offset", c.offset, "the excitation's offset (V or um)")->capture_default_str();
  s->add_option("--f-lo", c.f_lo, "the band's lower edge (Hz)")->capture_default_str();
  s->add_option("--f-hi", c.f_hi, "the band's upper edge (Hz)")->capture_default_str();
  s->add_option("--period", c.period, "samples per period (chirp, prbs, multisine) or Welch segment (noise)")->capture_default_str();
  s->add_option("--periods", c.periods, "measured periods (noise: segments, 50 % overlap)")->capture_default_str();
  s->add_option("--settle-periods", c.settle_periods, "periods played before the measured ones")->capture_default_str();
  s->add_option("--lines", c.lines, "multisine lines; stepped-sine frequencies")->capture_default_str();
  s->add_option("--cycles", c.cycles, "stepped sine: measured cycles per frequency")->capture_default_str();
  s->add_option("--settle", c.settle, "stepped sine: settling per frequency (s; at least 3 cycles)")->capture_default_str();
  s->add_option("--noise-seed", c.noise_seed, "the noise excitation's seed")->capture_default_str();
  s->add_flag("--closed-loop", c.closed_loop, "the excitation as the reference of the MRC loop (theta_c fixed at the initial estimate)");
  s->add_flag("--payload", c.payload, "the twin's stage with the payload (Table I case 1)");
  s->add_option("--plant", c.plant, "twin | ideal")->capture_default_str();
  s->add_option("--config", c.config, "the services' YAML: the twin, the design (fc, fs), the guard, the initial estimate");
  s->add_option("--modes", c.modes, "higher vibration modes tried in the fit (kept when the data show them)")->capture_default_str();
  s->add_flag("--fit-fc", c.fit_fc, "fit the sensor's and amplifier's filters' cut-off too (else the design's fc)");
  s->add_option("--fit-lo", c.fit_lo, "fit the lines from this frequency (Hz; default all)");
  s->add_option("--fit-hi", c.fit_hi, "fit the lines up to this frequency (Hz; default all)");
  s->add_option("--sweep", c.sweep, "Fig. 4: the gain at --sweep-frequency against these amplitudes (V, ascending, comma-separated)");
  s->add_option("--sweep-frequency", c.sweep_frequency, "the sweep's sine (Hz)")->capture_default_str();
  s->add_option("--sweep-cycles", c.sweep_cycles, "the sweep's measured cycles per amplitude")->capture_default_str();
  s->add_option("--sweep-settle", c.sweep_settle, "the sweep's settling before them (s: the creep)")->capture_default_str();
  s->add_option("--out", c.out, "write response.csv, ident.json, plant.yaml (mrac design --from) and response.png here");
  s->add_flag("--json", c.json, "print one JSON object");
  s->add_flag("--no-progress", c.no_progress, "no progress bar");
}

int run_ident(IdentCommand& c, std::ostream& out, std::ostream& err) {
  return guarded("mrac ident", err, [&]() -> int {
    const sim::IdentConfig ic = ident_config(c);
    if (!c.sweep.empty()) return run_sweep(c, ic, out);
    std::unique_ptr<ProgressBar> bar;
    if (!c.no_progress) bar = std::make_unique<ProgressBar>("mrac ident " + c.excitation);
    const auto t0 = std::chrono::steady_clock::now();
    sim::IdentResult r;
    try {
      r = sim::identify(ic, [&](double f) {
        if (bar) bar->update(static_cast<std::size_t>(f * 1000), 1000);
      });
    } catch (const std::invalid_argument& e) {
      throw InputError(e.what());
    }
    bar.reset();
    const double wall = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
    const bool twin = sim::twin_params(ic.sim).mode == twin::TwinParams::Mode::kTwin;
    const double f_max = std::min(2000.0, ic.excitation.f_hi_hz);
    const Against all = against_twin(ic, r, f_max, 0.0), clean = against_twin(ic, r, f_max, 0.95);
    const auto& f = r.fit;
    auto pct = [](double a, double b) { return 100.0 * (a / b - 1.0); };
    json j{{"excitation", excitation_json(r.excitation, ic.closed_loop)},
           {"closed_loop", ic.closed_loop},
           {"payload", ic.payload},
           {"plant", twin ? "twin" : "ideal"},
           {"response", {{"lines", r.response.f_hz.size()}, {"averages", r.response.averages}}},
           {"fit", fit_json(f)},
           {"truth", {{"b0", r.truth.b0}, {"a1", r.truth.a1}, {"a0", r.truth.a0}, {"f0_hz", r.truth.f0_hz()},
                      {"definition", "the twin's stage: Table I case " + std::string(ic.payload ? "1 (payload)" : "2 (no payload)")}}},
           {"error_pct", {{"b0", pct(f.b0.value, r.truth.b0)}, {"a1", pct(f.a1.value, r.truth.a1)},
                          {"a0", pct(f.a0.value, r.truth.a0)}, {"f0_hz", pct(f.f0_hz.value, r.truth.f0_hz())}}},
           {"against_twin_model", {{"up_to_hz", f_max}, {"max_db", all.db}, {"max_deg", all.deg}, {"lines", all.lines},
                                   {"coherent", {{"min_coherence", 0.95}, {"max_db", clean.db}, {"max_deg", clean.deg}, {"lines", clean.lines}}}}},
           {"wall_s", wall}};
    if (!c.out.empty()) {
      j["files"] = {c.out + "/response.csv", c.out + "/model.csv", c.out + "/ident.json", c.out + "/plant.yaml", c.out + "/response.png"};
      write_files(c.out, ic, r, j);
    }
    if (c.json) {
      out << j.dump(2) << "\n";
      return 0;
    }
    const auto& x = r.excitation.spec;
    out << std::setprecision(6) << "mrac ident: " << ident::to_string(x.kind) << ", " << x.amplitude
        << (ic.closed_loop ? " um reference (closed loop)" : " V at the DAC (open loop)") << " in [" << x.f_lo_hz << ", "
        << x.f_hi_hz << "] Hz, " << r.excitation.duration_s() << " s of the " << (twin ? "twin" : "ideal twin")
        << (ic.payload ? " with the payload" : "") << "; " << r.response.f_hz.size() << " lines, " << wall << " s wall\n";
    auto row = [&](const char* name, const ident::Estimate& e, double truth) {
      out << "  " << std::left << std::setw(8) << name << std::right << std::setw(13) << e.value << " +- " << std::setw(10)
          << e.sigma << "   truth " << std::setw(12) << truth << "  (" << std::showpos << std::setprecision(3) << pct(e.value, truth)
          << std::noshowpos << std::setprecision(6) << " %)\n";
    };
    row("b0", f.b0, r.truth.b0);
    row("a1", f.a1, r.truth.a1);
    row("a0", f.a0, r.truth.a0);
    row("f0 Hz", f.f0_hz, r.truth.f0_hz());
    row("zeta", f.zeta, r.truth.zeta());
    row("b0/a0", f.dc_gain, r.truth.dc_gain());
    if (f.fc_hz) out << "  fc Hz   " << std::setw(13) << f.fc_hz->value << " +- " << f.fc_hz->sigma << "\n";
    for (const auto& m : f.modes)
      out << "  mode    " << m.f_hz.value << " Hz +- " << m.f_hz.sigma << ", zeta " << m.zeta.value << ", gain " << m.gain_um_per_v.value
          << " um/V\n";
    out << "  the fit against the lines: rms " << std::setprecision(3) << f.rms_db << " dB, " << f.rms_deg << " deg (max " << f.max_db
        << " dB, " << f.max_deg << " deg)\n"
        << "  the measurement against the twin's linear model up to " << f_max << " Hz: max " << all.db << " dB, " << all.deg
        << " deg (" << all.lines << " lines; with coherence >= 0.95: " << clean.db << " dB, " << clean.deg << " deg, "
        << clean.lines << " lines)\n";
    if (!c.out.empty())
      out << "  wrote " << c.out << "/{response.csv,model.csv,ident.json,plant.yaml,response.png}; mrac design --from " << c.out
          << "/plant.yaml\n";
    return 0;
  });
}

}  // namespace nanomrac::cli
