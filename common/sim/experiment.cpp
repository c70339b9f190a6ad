#include "sim/experiment.hpp"

#include <algorithm>
#include <utility>
#include <cmath>
#include <stdexcept>

#include "estimation/run_estimator.hpp"
#include "loop/daq.hpp"
#include "loop/run_core.hpp"
#include "loop/theta_gate.hpp"
#include "sim/axis_run.hpp"


namespace nanomrac::sim {

void validate(const SimConfig& c) {
  loop::validate(c.experiment);
  estimation::validate(c.estimator);
  if (!c.experiment.staged() && c.experiment.samples(c.estimator.spec.fs) < 1)
    throw std::invalid_argument("experiment.duration = " + control::format_number(c.experiment.duration_s) +
                                " s is shorter than one sample (1/fs = " + control::format_number(1.0 / c.estimator.spec.fs) +
                                " s)");
  if (c.record_every < 1) throw std::invalid_argument("record_every must be >= 1");
  if (c.theta_delay < 1 || c.theta_delay > 400000)
    throw std::invalid_argument("estimator.theta_delay = " + std::to_string(c.theta_delay) +
                                " samples is out of range [1, 400000]");
  loop::validate_theta_schedule(c.theta_delay, c.estimator.map_every);
  estimation::validate(c.estimator);
}

control::PlantParameters effective_parameters(const twin::TwinParams& t, const control::PlantParameters& stage,
                                              double amplitude_v) {
  if (t.mode == twin::TwinParams::Mode::kIdeal) return stage;
  const twin::PiezoHysteresis h(t.hysteresis, 1.0 / t.fs_hz);
  control::PlantParameters p = stage;
  p.b0 *= h.describing_gain(amplitude_v);
  return p;
}

namespace {

constexpr std::uint64_t kRunId = 1;  // the offline run's id (the gate's and the DAQ's)

// Time (from sample `from`) after which v stays within 5 % of truth; nullopt if it is
// outside at the end. Sample i is at time i h.
std::optional<double> settle_time(double h, const std::vector<double>& v, std::size_t from, std::size_t to,
                                  double truth) {
  if (to <= from) return std::nullopt;
  const double tol = 0.05 * std::abs(truth);
  if (std::abs(v[to - 1] - truth) > tol) return std::nullopt;
  std::size_t i = to;
  while (i > from && std::abs(v[i - 1] - truth) <= tol) --i;
  return static_cast<double>(i - from) * h;
}

}  // namespace

SimConfig from_config(const config::ServiceConfig& c, const loop::RunSpec& run) {
  SimConfig s;
  s.experiment = run;
  s.twin = c.twin;
  s.estimator = c.estimator;
  s.anti_windup = c.loop.anti_windup;
  s.theta_delay = c.theta_delay;
  s.harmonics = c.loop.harmonics;
  s.harmonic_rate = c.loop.harmonic_rate;
  s.harmonic_first = c.loop.harmonic_first;
  s.max_theta_jump = c.loop.max_theta_jump;
  s.guard = c.loop.guard;
  s.stage = c.stage;
  return s;
}

twin::TwinParams twin_params(const SimConfig& cfg) {
  const loop::RunSpec& e = cfg.experiment;
  twin::TwinParams tp = cfg.twin;
  tp.fs_hz = cfg.estimator.spec.fs;
  tp.fc_hz = cfg.estimator.spec.omega_c / (2.0 * M_PI);
  tp.before = e.payload_at_start ? control::table1::kWithPayload : control::table1::kWithoutPayload;
  tp.after = control::table1::kWithPayload;
  // (An identification run measures one configuration: its payload does not change.)
  tp.change_time_s = (!e.payload_at_start && !e.identification() && (e.unlimited() || e.change_time_s < e.duration_s))
                         ? e.change_time_s
                         : std::numeric_limits<double>::infinity();
  return tp;
}

loop::CoreConfig core_config(const SimConfig& cfg, loop::ApplyPolicy policy) {
  loop::CoreConfig c;
  c.spec = cfg.estimator.spec;
  c.run = cfg.experiment;
  const twin::TwinParams tp = twin_params(cfg);
  if (cfg.anti_windup && tp.mode == twin::TwinParams::Mode::kTwin) {
    c.output_limit_v = std::min(tp.dac_range_v * tp.amp_gain, tp.amp_limit_v);
    c.anti_windup = true;
  }
  c.harmonics = cfg.harmonics;
  c.harmonic_rate = cfg.harmonic_rate;
  c.harmonic_first = cfg.harmonic_first;
  c.policy = policy;
  if (cfg.experiment.identification()) {
    ident::ExcitationSpec x = cfg.experiment.excitation;
    x.fs = cfg.estimator.spec.fs;
    c.excitation = std::make_shared<const std::vector<double>>(ident::make_excitation(x).x);
    c.open_loop = cfg.experiment.open_loop;
  }
  return c;
}

estimation::EstimatorConfig estimator_config(const SimConfig& cfg) {
  estimation::EstimatorConfig e = cfg.estimator;
  e.prefilter.fr_hz = cfg.experiment.fr_hz;
  return e;
}

namespace {

/// What a run keeps besides the decimated trace: the full-rate estimate history (for the
/// convergence times: 1/record_every would blur them), the amplifier voltage's range in
/// the windows the truth is evaluated at, and the mean estimate of the last second.
struct RunStatistics {
  std::vector<double> b0, a1, a0;
  double ua_min[2] = {1e300, 1e300}, ua_max[2] = {-1e300, -1e300};
  double mb0 = 0, ma1 = 0, ma0 = 0;
  std::uint64_t nlast = 0;

  explicit RunStatistics(std::uint64_t n) {
    b0.reserve(n);
    a1.reserve(n);
    a0.reserve(n);
  }
  /// seg: 0 before the payload change, 1 after; in_window: k is in that segment's window.
  void add(const control::PlantParameters& th, int seg, bool in_window, double ua, bool last_second) {
    b0.push_back(th.b0);
    a1.push_back(th.a1);
    a0.push_back(th.a0);
    if (in_window) {
      ua_min[seg] = std::min(ua_min[seg], ua);
      ua_max[seg] = std::max(ua_max[seg], ua);
    }
    if (last_second) {
      mb0 += th.b0;
      ma1 += th.a1;
      ma0 += th.a0;
      ++nlast;
    }
  }
  /// The truth (Table I, or the twin's effective values at the measured amplitude) and the
  /// convergence times against it.
  void finish(SimResult& res, const twin::TwinParams& tp, double h, std::uint64_t k_change) const {
    if (nlast > 0) res.mean_last_second = {mb0 / nlast, ma1 / nlast, ma0 / nlast};
    res.amplitude_before_v = ua_max[0] > ua_min[0] ? 0.5 * (ua_max[0] - ua_min[0]) : 0.0;
    res.amplitude_after_v = ua_max[1] > ua_min[1] ? 0.5 * (ua_max[1] - ua_min[1]) : 0.0;
    res.truth_before = effective_parameters(tp, tp.before, res.amplitude_before_v);
    res.truth_after = effective_parameters(tp, tp.after, res.amplitude_after_v);
    const std::size_t m = b0.size();
    const std::size_t kc = std::min<std::size_t>(m, static_cast<std::size_t>(k_change));
    res.convergence.b0 = settle_time(h, b0, 0, kc, res.truth_before.b0);
    res.convergence.a1 = settle_time(h, a1, 0, kc, res.truth_before.a1);
    res.convergence.a0 = settle_time(h, a0, 0, kc, res.truth_before.a0);
    if (res.has_change) {
      res.convergence_after_change.b0 = settle_time(h, b0, kc, m, res.truth_after.b0);
      res.convergence_after_change.a1 = settle_time(h, a1, kc, m, res.truth_after.a1);
      res.convergence_after_change.a0 = settle_time(h, a0, kc, m, res.truth_after.a0);
    }
  }
};

}  // namespace

SimResult run(const SimConfig& cfg, const std::function<void(double)>& progress) {
  validate(cfg);
  if (cfg.experiment.staged())
    throw std::invalid_argument(std::string("experiment.reference = ") + loop::to_string(cfg.experiment.reference) +
                                " is a run of the two-axis stage: sim::scan (mrac scan, mrac move), not a run of one axis");
  const loop::RunSpec& e = cfg.experiment;
  const twin::TwinParams tp = twin_params(cfg);
  // The run's driver is the loop service's (loop/run_core.hpp) over the in-process twin,
  // and its estimator the estimator service's (RunEstimator), its theta_c passing the
  // loop's gate: one set of rules offline and through the services.
  loop::TwinDaq daq;
  const std::atomic<bool> never{false};
  (void)daq.start(kRunId, tp, never);
  const twin::DigitalTwin& plant = *daq.twin();

  const control::DesignSpec& spec = cfg.estimator.spec;
  const double h = 1.0 / spec.fs;
  AxisRun axis(cfg, core_config(cfg), kRunId);
  estimation::RunEstimator& est = axis.est;
  loop::RunCore& run = axis.core;

  const std::uint64_t n = e.samples(spec.fs);
  const std::uint64_t k_change = std::isinf(tp.change_time_s)
                                     ? n
                                     : static_cast<std::uint64_t>(std::llround(tp.change_time_s * spec.fs));
  const std::uint64_t fs_samples = static_cast<std::uint64_t>(spec.fs);
  const std::uint64_t last_second = n > fs_samples ? n - fs_samples : 0;
  const std::uint64_t before_window = k_change > fs_samples ? k_change - fs_samples : 0;
  loop::TrackingMetrics metrics(last_second, fs_samples / loop::TrackingMetrics::kBuckets);

  SimResult res;
  res.has_change = k_change < n;
  Trace& tr = res.trace;
  const std::size_t cap = static_cast<std::size_t>(n / cfg.record_every + 1);
  for (auto* v : {&tr.t, &tr.r, &tr.ym, &tr.y_true, &tr.y, &tr.u, &tr.b0, &tr.a1, &tr.a0}) v->reserve(cap);
  RunStatistics stats(n);
  const std::uint64_t progress_every = std::max<std::uint64_t>(1, n / 100);
  loop::LoopSample s;
  for (std::uint64_t k = 0; k < n; ++k) {
    const double t = static_cast<double>(k) * h;
    const AxisRun::Out o = axis.step(daq, k, s);
    const loop::RunCore::Step step = o.step;
    if (!o.sampled) {
      res.diverged = true;
      res.diverged_what = "loop: " + run.describe(step, k);
      res.diverged_at_s = t;
      break;
    }
    if (o.st.restarted && !res.diverged) {
      // The estimator restarts and the run goes on (as in the services); offline, the run
      // is reported diverged from here.
      res.diverged = true;
      res.diverged_what = "estimator: " + estimation::describe_restart(o.st, k);
      res.diverged_at_s = t;
    }
    if (plant.saturated()) ++res.saturated_samples;

    const control::PlantParameters th = est.estimator().estimate();
    metrics.add(k, s.r, s.ym, s.y);
    const int seg = (res.has_change && k >= k_change) ? 1 : 0;
    stats.add(th, seg, (seg == 0 && k >= before_window && k < k_change) || (seg == 1 && k >= last_second),
              plant.amplifier_voltage(), k >= last_second);
    if (k % static_cast<std::uint64_t>(cfg.record_every) == 0) {
      tr.t.push_back(t);
      tr.r.push_back(s.r);
      tr.ym.push_back(s.ym);
      tr.y_true.push_back(plant.true_position());
      tr.y.push_back(s.y);
      tr.u.push_back(s.u);
      tr.b0.push_back(th.b0);
      tr.a1.push_back(th.a1);
      tr.a0.push_back(th.a0);
    }
    if (step == loop::RunCore::Step::kGuard) {
      // A fault ends the run (DAC to safe_u in the services): reported, whatever the estimator did.
      res.diverged = true;
      res.diverged_what = "loop: " + run.describe(step, k);
      res.diverged_at_s = t;
      break;
    }
    if (progress && k % progress_every == 0) progress(static_cast<double>(k) / static_cast<double>(n));
  }
  if (est.restarts() > 1 && res.diverged_what.rfind("estimator: ", 0) == 0)
    res.diverged_what += " (" + std::to_string(est.restarts()) + " restarts in the run)";
  res.samples = stats.b0.size();
  res.theta_c_updates = run.core().theta_applied();
  res.refusals = est.estimator().refusals() + axis.gate_refusals;
  res.last_refusal = axis.gate_refusals ? "loop: " + axis.gate_refusal
                                   : est.estimator().refusals() ? est.estimator().last_refusal_reason() : "";
  res.final_estimate = est.estimator().estimate();
  // The last second of a complete run; the samples that ran when it diverged.
  res.tracking = res.diverged ? metrics.whole_run() : metrics.final_window();
  stats.finish(res, tp, h, k_change);
  if (progress) progress(1.0);
  return res;
}

}  // namespace nanomrac::sim
