#include "sim_command.hpp"

#include <cerrno>
#include <chrono>
#include <cstdlib>
#include <limits>
#include <cmath>
#include <cstdio>
#include <fstream>
#include <iomanip>
#include <iostream>
#include <sstream>
#include <unistd.h>

#include <nlohmann/json.hpp>

#include "design_config.hpp"
#include "figures.hpp"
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

void write_csv(const std::string& path, const sim::Trace& tr) {
  std::ofstream f(path);
  if (!f) throw InputError("--csv " + path + ": cannot open the file for writing");
  // 17 significant digits: the values read back exactly (comparable bit for bit).
  f << "t_s,r_um,y_m_um,y_true_um,y_um,u_dac_v,b0_hat,a1_hat,a0_hat\n" << std::setprecision(17);
  for (std::size_t i = 0; i < tr.t.size(); ++i)
    f << tr.t[i] << ',' << tr.r[i] << ',' << tr.ym[i] << ',' << tr.y_true[i] << ',' << tr.y[i] << ',' << tr.u[i] << ','
      << tr.b0[i] << ',' << tr.a1[i] << ',' << tr.a0[i] << '\n';
  if (!f) throw std::runtime_error("--csv " + path + ": write failed");
}

}  // namespace

void add_sim_command(CLI::App& app, SimCommand& c) {
  CLI::App* s = app.add_subcommand("sim", "run the paper's experiments offline on the digital twin");
  c.sub = s;
  s->add_option("--experiment", c.experiment, "payload-step | stationary-1 | stationary-2 | stationary-3")->capture_default_str();
  s->add_option("--plant", c.plant, "ideal | twin")->capture_default_str();
  s->add_option("--duration", c.duration, "experiment length (s); default: the preset's (10 s)");
  s->add_option("--seed", c.seed, "twin noise seed, an integer in [0, 2^64 - 1]")->capture_default_str();
  s->add_flag("--json", c.json, "print one JSON object");
  s->add_option("--csv", c.csv, "write every sample: t, r, y_m, y_true, y (measured), u_dac, theta_hat");
  s->add_option("--plot", c.plot, "write PREFIX_estimates.png (Fig. 10) and PREFIX_response.png (Fig. 11)");
  s->add_flag("--anti-windup", c.anti_windup, "stop the controller's integrator at the DAC limits");
  s->add_option("--amplitude", c.amplitude, "reference amplitude (um); default: the preset's");
  s->add_option("--harmonics", c.harmonics, "adaptive harmonic feedforward on this many odd harmonics of fr (0: off)")->capture_default_str();
  s->add_option("--harmonic-rate", c.harmonic_rate, "its adaptation rate (1/s)")->capture_default_str();
  s->add_option("--harmonic-first", c.harmonic_first, "lowest odd harmonic it corrects (1 includes the fundamental)")->capture_default_str();
  add_estimator_flags(s, c.est);
  s->add_flag("--no-progress", c.no_progress, "no progress bar");
  s->add_option("--config", c.config, "the services' YAML: the same experiment as a distributed run (flags override it)");
  s->add_option("--theta-delay", c.theta_delay, "D: theta_c mapped at sample k applies from k + D (the services' valid_from)")->capture_default_str();
  s->add_option("--change-time", c.change_time, "payload change time (s); default: the preset's");
}

namespace {

/// The experiment `mrac sim` runs: the preset or the --config file, overlaid with the flags
/// (InputError naming the bad one).
sim::SimConfig sim_config_of(SimCommand& c) {
  sim::SimConfig cfg;
  try {
    if (!c.config.empty()) {
      const config::ServiceConfig sc = config::load_service_config(c.config);
      cfg = sim::from_config(sc, sc.run);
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
    if (given("--seed")) cfg.twin.seed = parse_u64("--seed", c.seed);
    if (given("--anti-windup")) cfg.anti_windup = c.anti_windup;
    if (given("--harmonics")) cfg.harmonics = c.harmonics;
    if (given("--harmonic-rate")) cfg.harmonic_rate = c.harmonic_rate;
    if (given("--harmonic-first")) cfg.harmonic_first = c.harmonic_first;
    if (cfg.harmonics < 0 || c.harmonics > control::HarmonicFeedforward::kMaxHarmonics)
      throw std::invalid_argument("--harmonics = " + std::to_string(c.harmonics) + " is out of range [0, 16]");
    apply_estimator_flags(c.sub, c.est, !from_file, cfg.estimator, cfg.experiment);
    cfg.record_every = (c.csv.empty() && c.plot.empty()) ? 1000000 : 1;
    sim::validate(cfg);
    if (c.sub->count("--change-time")) loop::validate_change_time(cfg.experiment);
    twin::validate(cfg.twin);
  } catch (const std::invalid_argument& ex) {
    throw InputError(ex.what());
  }
  return cfg;
}

// What the estimates converge to. Not what `mrac report` shows as truth: mrac-plant records
// the twin's stage, Table I's nominal (small-signal) values.
struct Truth {
  bool ideal;
  std::string plant, effective, definition;
};
Truth truth_of(const sim::SimConfig& cfg) {
  Truth t;
  t.ideal = cfg.twin.mode == twin::TwinParams::Mode::kIdeal;
  t.plant = t.ideal ? "ideal" : "twin";
  t.effective =
      "the twin's effective parameters: Table I with b0 x the hysteresis describing gain at the run's piezo amplitude";
  t.definition = t.ideal ? "Table I's nominal values (the ideal twin has no hysteresis)"
                         : t.effective + ", not Table I's nominal values";
  return t;
}

/// The run's result as `mrac sim --json` prints it.
json sim_json(const sim::SimConfig& cfg, const sim::SimResult& r, double wall) {
  const Truth truth = truth_of(cfg);
  json j;
  // The configuration in effect (file and flags merged), not the flags' values.
  const auto& ee = cfg.experiment;
  const auto& est = cfg.estimator;
  const control::PlantParameters p0 = loop::initial_estimate(ee);
  j["experiment"] = {{"name", ee.name}, {"reference", loop::to_string(ee.reference)},
                     {"plant", truth.plant}, {"duration_s", ee.duration_s},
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
                {"definition", truth.definition},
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
  return j;
}

/// The run's result as text.
void print_sim(std::ostream& out, const sim::SimConfig& cfg, const sim::SimResult& r, double wall) {
  const Truth truth = truth_of(cfg);
  const auto& est = cfg.estimator;
  auto line = [&](const char* name, const control::PlantParameters& p) {
    out << "  " << std::left << std::setw(24) << name << std::right << "b0 " << std::setw(10) << p.b0 << "  a1 "
        << std::setw(9) << p.a1 << "  a0 " << std::setw(10) << p.a0 << "  b0/a0 " << p.dc_gain() << " um/V\n";
  };
  out << std::setprecision(4);
  out << "mrac sim " << cfg.experiment.name << " (" << truth.plant << ", " << estimation::to_string(est.law.kind)
      << " law, prefilter " << estimation::to_string(est.prefilter.kind) << "), " << cfg.experiment.duration_s << " s in " << wall << " s wall\n";
  if (truth.ideal) {
    out << "  truth: " << truth.definition << "\n";
  } else {
    out << "  truth: " << truth.effective << " (" << r.amplitude_before_v << " V";
    if (r.has_change) out << " before, " << r.amplitude_after_v << " V after the change";
    out << "), not Table I's nominal values\n";
  }
  // A change the experiment names (its preset's or the file's) that the run's duration cuts
  // off is said, not dropped in silence (an explicit --change-time there is refused above).
  if (!r.has_change && std::isfinite(cfg.experiment.change_time_s))
    out << "  payload change: none (the experiment's at " << cfg.experiment.change_time_s
        << " s is at or after the run's end, " << cfg.experiment.duration_s << " s)\n";
  line(truth.ideal ? "Table I truth, before" : "effective truth, before", r.truth_before);
  if (r.has_change) line(truth.ideal ? "Table I truth, after" : "effective truth, after", r.truth_after);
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

}  // namespace

int run_sim(SimCommand& c, std::ostream& out, std::ostream& err) {
  return guarded("mrac sim", err, [&]() -> int {
    const sim::SimConfig cfg = sim_config_of(c);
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
    if (!c.csv.empty()) write_csv(c.csv, r.trace);
    if (!c.plot.empty())
      write_figures(c.plot, r.trace, {cfg.experiment.name, cfg.experiment.amplitude_um, cfg.experiment.fr_hz,
                                      r.has_change, cfg.experiment.change_time_s, r.truth_before, r.truth_after});
    if (c.json)
      out << sim_json(cfg, r, wall).dump(2) << "\n";
    else
      print_sim(out, cfg, r, wall);
    return 0;
  });
}

}  // namespace nanomrac::cli
