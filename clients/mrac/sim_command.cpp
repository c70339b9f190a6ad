#include "sim_command.hpp"

#include <chrono>
#include <cmath>
#include <cstdio>
#include <fstream>
#include <iomanip>
#include <iostream>
#include <sstream>
#include <unistd.h>

#include <nlohmann/json.hpp>

#include "design_config.hpp"
#include "gnuplot.hpp"
#include "control/harmonic_feedforward.hpp"
#include "config/service_config.hpp"
#include "sim/experiment.hpp"
#include "terminal.hpp"

namespace nanomrac::cli {

namespace {
using nlohmann::json;

json params_json(const control::PlantParameters& p) {
  return {{"b0", p.b0}, {"a1", p.a1}, {"a0", p.a0}, {"dc_gain_um_per_v", p.dc_gain()}};
}
json opt(const std::optional<double>& v) { return v ? json(*v) : json(nullptr); }
json times_json(const sim::ParamTimes& t) { return {{"b0", opt(t.b0)}, {"a1", opt(t.a1)}, {"a0", opt(t.a0)}}; }

Eigen::Vector3d parse_gamma(const std::string& s, const char* flag = "--gamma") {
  Eigen::Vector3d g;
  char c1 = 0, c2 = 0;
  std::istringstream is(s);
  if (!(is >> g[0] >> c1 >> g[1] >> c2 >> g[2]) || c1 != ',' || c2 != ',' || !is.eof())
    throw InputError(std::string(flag) + " = '" + s + "': expected three comma-separated numbers (b0, a1, a0 order), e.g. 5e6,5e1,5e7");
  return g;
}

void parse_band(const std::string& s, double& lo, double& hi) {
  char c = 0;
  std::istringstream is(s);
  if (!(is >> lo >> c >> hi) || c != ':' || !is.eof())
    throw InputError("--w1 = '" + s + "': expected LO:HI in Hz, e.g. 475:900");
}

void write_csv(const std::string& path, const sim::Trace& tr) {
  std::ofstream f(path);
  if (!f) throw InputError("--csv " + path + ": cannot open the file for writing");
  f << "t_s,r_um,y_m_um,y_true_um,y_um,u_dac_v,b0_hat,a1_hat,a0_hat\n" << std::setprecision(10);
  for (std::size_t i = 0; i < tr.t.size(); ++i)
    f << tr.t[i] << ',' << tr.r[i] << ',' << tr.ym[i] << ',' << tr.y_true[i] << ',' << tr.y[i] << ',' << tr.u[i] << ','
      << tr.b0[i] << ',' << tr.a1[i] << ',' << tr.a0[i] << '\n';
  if (!f) throw std::runtime_error("--csv " + path + ": write failed");
}

void write_plots(const std::string& prefix, const sim::SimResult& r, const sim::SimConfig& c) {
  // Estimates decimated to 2 kHz (Fig. 10); the response of the last two periods at full rate (Fig. 11).
  const TempFile data("mrac-sim");
  const std::string& tmp = data.path();
  const sim::Trace& tr = r.trace;
  {
    std::ofstream f(tmp);
    f << std::setprecision(9);
    const std::size_t n = tr.t.size();
    const std::size_t every = std::max<std::size_t>(1, n / 20000);
    const double tail = tr.t.empty() ? 0.0 : tr.t.back() - 2.0 / c.experiment.fr_hz;
    for (std::size_t i = 0; i < n; ++i)
      if (i % every == 0 || tr.t[i] >= tail)
        f << tr.t[i] << ' ' << tr.b0[i] << ' ' << tr.a1[i] << ' ' << tr.a0[i] << ' ' << tr.r[i] << ' ' << tr.ym[i]
          << ' ' << tr.y[i] << ' ' << (tr.y[i] - tr.ym[i]) << '\n';
  }
  const double tc = c.experiment.change_time_s;
  const bool change = r.has_change;
  auto truth_line = [&](double before, double after) {
    std::ostringstream s;
    s << "(x < " << (change ? tc : 1e9) << " ? " << before << " : " << after << ")";
    return s.str();
  };
  const double t_end = tr.t.empty() ? 0.0 : tr.t.back();
  std::ostringstream s;
  s << std::setprecision(10);
  s << "set terminal pngcairo size 900,800 font 'Sans,10'\nset grid\n"
    << "set output " << gnuplot_quote(prefix + "_estimates.png") << "\n"
    << "set multiplot layout 3,1 title 'Estimated parameters: " << c.experiment.name << ", " << c.experiment.amplitude_um
    << " um " << c.experiment.fr_hz << " Hz triangle (dashed: truth)'\n"
    << "set ylabel 'b_0 (um/s^2V)'\nplot " << gnuplot_quote(tmp) << " using 1:2 with lines lw 1.5 title 'b0 estimate', "
    << truth_line(r.truth_before.b0, r.truth_after.b0) << " with lines dt 2 lc rgb 'black' title 'truth'\n"
    << "set ylabel 'a_1 (1/s)'\nplot " << gnuplot_quote(tmp) << " using 1:3 with lines lw 1.5 title 'a1 estimate', "
    << truth_line(r.truth_before.a1, r.truth_after.a1) << " with lines dt 2 lc rgb 'black' title 'truth'\n"
    << "set ylabel 'a_0 (1/s^2)'\nset xlabel 'time (s)'\nplot " << gnuplot_quote(tmp)
    << " using 1:4 with lines lw 1.5 title 'a0 estimate', " << truth_line(r.truth_before.a0, r.truth_after.a0)
    << " with lines dt 2 lc rgb 'black' title 'truth'\nunset multiplot\n"
    << "set output " << gnuplot_quote(prefix + "_response.png") << "\nunset xlabel\n"
    << "set multiplot layout 2,1 title 'Stationary response, last two periods'\n"
    << "set xrange [" << t_end - 2.0 / c.experiment.fr_hz << ":" << t_end << "]\n"
    << "set ylabel 'position (um)'\nplot " << gnuplot_quote(tmp) << " using 1:5 with lines dt 3 title 'r', '' using 1:6 with lines lw 1.5 title 'y_m', '' using 1:7 with lines lw 1.5 title 'y (measured)'\n"
    << "set ylabel 'e = y - y_m (um)'\nset xlabel 'time (s)'\nplot " << gnuplot_quote(tmp)
    << " using 1:8 with lines lw 1.5 title 'e'\nunset multiplot\n";
  run_gnuplot(s.str());
}

}  // namespace

void add_sim_command(CLI::App& app, SimCommand& c) {
  CLI::App* s = app.add_subcommand("sim", "run the paper's experiments offline on the digital twin");
  c.sub = s;
  s->add_option("--experiment", c.experiment, "payload-step | stationary-1 | stationary-2 | stationary-3")->capture_default_str();
  s->add_option("--plant", c.plant, "ideal | twin")->capture_default_str();
  s->add_option("--initial-estimate-scale", c.initial_scale, "initial theta_hat = X x the true no-payload values")->capture_default_str();
  s->add_option("--initial-estimate", c.initial_estimate, "initial theta_hat as b0,a1,a0 (overrides the scale)");
  s->add_option("--prefilter", c.prefilter, "paper (Wp = W1 + k2 W2, eq. 11) | none (a low-pass)")->capture_default_str();
  s->add_option("--law", c.law, "integral | gradient | least-squares")->capture_default_str();
  s->add_option("--duration", c.duration, "experiment length (s); default: the preset's (10 s)");
  s->add_option("--seed", c.seed, "twin noise seed")->capture_default_str();
  s->add_flag("--json", c.json, "print one JSON object");
  s->add_option("--csv", c.csv, "write every sample: t, r, y_m, y_true, y (measured), u_dac, theta_hat");
  s->add_option("--plot", c.plot, "write PREFIX_estimates.png (Fig. 10) and PREFIX_response.png (Fig. 11)");
  s->add_option("--map-every", c.map_every, "samples between theta_p -> theta_c mappings (1 = every sample)")->capture_default_str();
  s->add_option("--kappa", c.kappa, "forgetting factor kappa (1/s)")->capture_default_str();
  s->add_option("--alpha0", c.alpha0, "normalisation constant alpha0")->capture_default_str();
  s->add_option("--gamma", c.gamma, "adaptive gains g_b0,g_a1,g_a0 (diagonal of Gamma)")->capture_default_str();
  s->add_flag("--projection", c.projection, "project the estimates onto physical bounds");
  s->add_option("--dead-zone", c.dead_zone, "adaptation dead zone on |eps| m (0: off)")->capture_default_str();
  s->add_flag("--anti-windup", c.anti_windup, "stop the controller's integrator at the DAC limits");
  s->add_option("--k2", c.k2, "pre-filter gain k2 of W2")->capture_default_str();
  s->add_option("--w1", c.w1, "pre-filter band W1, LO:HI in Hz")->capture_default_str();
  s->add_option("--amplitude", c.amplitude, "reference amplitude (um); default: the preset's");
  s->add_option("--harmonics", c.harmonics, "adaptive harmonic feedforward on this many odd harmonics of fr (0: off)")->capture_default_str();
  s->add_option("--harmonic-rate", c.harmonic_rate, "its adaptation rate (1/s)")->capture_default_str();
  s->add_option("--harmonic-first", c.harmonic_first, "lowest odd harmonic it corrects (1 includes the fundamental)")->capture_default_str();
  s->add_flag("--no-progress", c.no_progress, "no progress bar");
  s->add_option("--config", c.config, "the services' YAML: the same experiment as a distributed run (flags override it)");
  s->add_option("--theta-delay", c.theta_delay, "D: theta_c mapped at sample k applies from k + D (the services' valid_from)")->capture_default_str();
  s->add_option("--change-time", c.change_time, "payload change time (s); default: the preset's");
}

int run_sim(SimCommand& c, std::ostream& out, std::ostream& err) {
  return guarded("mrac sim", err, [&]() -> int {
    sim::SimConfig cfg;
    try {
      if (!c.config.empty()) {
        const config::ServiceConfig sc = config::load_service_config(c.config);
        cfg = config::to_sim(sc, sc.run);
        if (c.sub->count("--experiment")) cfg.experiment = loop::preset(c.experiment);
      } else {
        cfg.experiment = loop::preset(c.experiment);
        cfg.theta_delay = 1;
      }
      if (c.sub->count("--theta-delay")) cfg.theta_delay = c.theta_delay;
      if (c.sub->count("--change-time")) cfg.experiment.change_time_s = c.change_time;
      const bool from_file = !c.config.empty();
      auto given = [&](const char* flag) { return !from_file || c.sub->count(flag) > 0; };
      if (given("--plant")) {
        if (c.plant == "ideal") cfg.twin.mode = twin::TwinParams::Mode::kIdeal;
        else if (c.plant == "twin") cfg.twin.mode = twin::TwinParams::Mode::kTwin;
        else throw std::invalid_argument("--plant = '" + c.plant + "' is unknown (allowed: ideal, twin)");
      }
      if (c.sub->count("--duration")) cfg.experiment.duration_s = c.duration;
      if (c.sub->count("--amplitude")) cfg.experiment.amplitude_um = c.amplitude;
      if (given("--seed")) cfg.twin.seed = c.seed;
      if (given("--initial-estimate-scale")) cfg.experiment.initial_estimate_scale = c.initial_scale;
      if (!c.initial_estimate.empty()) {
        const Eigen::Vector3d v = parse_gamma(c.initial_estimate, "--initial-estimate");
        cfg.experiment.initial_estimate = control::PlantParameters{v[0], v[1], v[2]};
      }
      if (given("--anti-windup")) cfg.anti_windup = c.anti_windup;
      if (given("--harmonics")) cfg.harmonics = c.harmonics;
      if (given("--harmonic-rate")) cfg.harmonic_rate = c.harmonic_rate;
      if (given("--harmonic-first")) cfg.harmonic_first = c.harmonic_first;
      if (cfg.harmonics < 0 || c.harmonics > control::HarmonicFeedforward::kMaxHarmonics)
        throw std::invalid_argument("--harmonics = " + std::to_string(c.harmonics) + " is out of range [0, 16]");
      auto& e = cfg.estimator;
      if (given("--prefilter")) e.prefilter.kind = estimation::parse_prefilter_kind(c.prefilter);
      if (given("--k2")) e.prefilter.k2 = c.k2;
      if (given("--w1")) parse_band(c.w1, e.prefilter.w1_lo_hz, e.prefilter.w1_hi_hz);
      if (given("--law")) e.law.kind = estimation::parse_law_kind(c.law);
      if (given("--kappa")) e.law.kappa = c.kappa;
      if (given("--alpha0")) e.law.alpha0 = c.alpha0;
      if (given("--gamma")) e.law.gamma = parse_gamma(c.gamma);
      if (given("--projection")) e.law.projection = c.projection;
      if (given("--dead-zone")) e.law.dead_zone = c.dead_zone;
      if (given("--map-every")) e.map_every = c.map_every;
      cfg.record_every = (c.csv.empty() && c.plot.empty()) ? 1000000 : 1;
      sim::validate(cfg);
      twin::validate(cfg.twin);
    } catch (const std::invalid_argument& ex) {
      throw InputError(ex.what());
    }
    std::unique_ptr<ProgressBar> bar;
    if (!c.no_progress) bar = std::make_unique<ProgressBar>("mrac sim " + c.experiment);
    const auto t0 = std::chrono::steady_clock::now();
    sim::SimResult r;
    try {
      r = sim::run(cfg, [&](double f) {
        if (bar) bar->update(static_cast<std::size_t>(f * 1000), 1000);
      });
    } catch (const std::invalid_argument& ex) {
      throw InputError(ex.what());
    }
    const double wall = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
    bar.reset();
    if (r.diverged) {
      err << "mrac sim: diverged: " << r.diverged_what << " at t = " << r.diverged_at_s << " s\n";
      if (c.json)
        out << json{{"diverged", true}, {"what", r.diverged_what}, {"at_s", r.diverged_at_s}}.dump(2) << "\n";
      return 3;
    }
    const std::string plant_name = cfg.twin.mode == twin::TwinParams::Mode::kIdeal ? "ideal" : "twin";
    if (!c.csv.empty()) write_csv(c.csv, r.trace);
    if (!c.plot.empty()) write_plots(c.plot, r, cfg);
    json j;
    // The configuration in effect (file and flags merged), not the flags' values.
    const auto& ee = cfg.experiment;
    const auto& est = cfg.estimator;
    const control::PlantParameters p0 = loop::initial_estimate(ee);
    j["experiment"] = {{"name", ee.name}, {"reference", loop::to_string(ee.reference)},
                       {"plant", plant_name}, {"duration_s", ee.duration_s},
                       {"amplitude_um", ee.amplitude_um}, {"fr_hz", ee.fr_hz},
                       {"payload_at_start", ee.payload_at_start},
                       {"change_time_s", r.has_change ? json(ee.change_time_s) : json(nullptr)},
                       {"adapt", ee.adapt},
                       {"law", estimation::to_string(est.law.kind)}, {"prefilter", estimation::to_string(est.prefilter.kind)},
                       {"map_every", est.map_every}, {"theta_delay", cfg.theta_delay},
                       {"initial_estimate", params_json(p0)}, {"seed", cfg.twin.seed},
                       {"projection", est.law.projection}, {"dead_zone", est.law.dead_zone},
                       {"anti_windup", cfg.anti_windup}, {"harmonics", cfg.harmonics}};
    j["truth"] = {{"before", params_json(r.truth_before)}, {"after", r.has_change ? params_json(r.truth_after) : json(nullptr)},
                  {"definition", plant_name == "ideal" ? "Table I" : "Table I with b0 x the hysteresis describing gain at the measured piezo amplitude"},
                  {"piezo_amplitude_v", {{"before", r.amplitude_before_v}, {"after", r.has_change ? json(r.amplitude_after_v) : json(nullptr)}}}};
    j["estimates"] = {{"final", params_json(r.final_estimate)}, {"mean_last_second", params_json(r.mean_last_second)}};
    j["convergence_s"] = times_json(r.convergence);
    j["convergence_after_change_s"] = r.has_change ? times_json(r.convergence_after_change) : json(nullptr);
    j["tracking"] = {{"window", "last second"}, {"rmse_um", r.tracking.rmse_um}, {"rmse_rel", r.tracking.rmse_rel},
                     {"max_err_um", r.tracking.max_err_um}, {"max_err_rel", r.tracking.max_err_rel}};
    j["theta_c"] = {{"updates", r.theta_c_updates}, {"refusals", r.refusals}, {"last_refusal", r.last_refusal}};
    j["saturated_samples"] = r.saturated_samples;
    j["samples"] = r.samples;
    j["wall_s"] = wall;
    if (c.json) {
      out << j.dump(2) << "\n";
    } else {
      auto line = [&](const char* name, const control::PlantParameters& p) {
        out << "  " << std::left << std::setw(22) << name << std::right << "b0 " << std::setw(10) << p.b0 << "  a1 "
            << std::setw(9) << p.a1 << "  a0 " << std::setw(10) << p.a0 << "  b0/a0 " << p.dc_gain() << " um/V\n";
      };
      out << std::setprecision(4);
      out << "mrac sim " << cfg.experiment.name << " (" << plant_name << ", " << estimation::to_string(est.law.kind)
          << " law, prefilter " << estimation::to_string(est.prefilter.kind) << "), " << cfg.experiment.duration_s << " s in " << wall << " s wall\n";
      line("truth (before)", r.truth_before);
      if (r.has_change) line("truth (after change)", r.truth_after);
      line("estimate, final", r.final_estimate);
      line("estimate, last 1 s", r.mean_last_second);
      auto t = [](const std::optional<double>& v) { return v ? std::to_string(*v) + " s" : std::string("never"); };
      out << "  within 5 % after     b0 " << t(r.convergence.b0) << ", a1 " << t(r.convergence.a1) << ", a0 "
          << t(r.convergence.a0) << "\n";
      if (r.has_change)
        out << "  ... after the change b0 " << t(r.convergence_after_change.b0) << ", a1 "
            << t(r.convergence_after_change.a1) << ", a0 " << t(r.convergence_after_change.a0) << "\n";
      out << "  tracking (last 1 s)  RMSE " << r.tracking.rmse_um << " um (" << 100 * r.tracking.rmse_rel
          << " %), max " << r.tracking.max_err_um << " um (" << 100 * r.tracking.max_err_rel << " %)\n";
      out << "  theta_c updates " << r.theta_c_updates << ", refusals " << r.refusals << ", saturated samples "
          << r.saturated_samples << "\n";
    }
    return 0;
  });
}

}  // namespace nanomrac::cli
