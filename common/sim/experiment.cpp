#include "sim/experiment.hpp"

#include <algorithm>
#include <utility>
#include <cmath>
#include <stdexcept>


namespace nanomrac::sim {

void validate(const SimConfig& c) {
  loop::validate(c.experiment);
  estimation::validate(c.estimator);
  if (c.experiment.samples(c.estimator.spec.fs) < 1)
    throw std::invalid_argument("experiment.duration = " + control::format_number(c.experiment.duration_s) +
                                " s is shorter than one sample (1/fs = " + control::format_number(1.0 / c.estimator.spec.fs) +
                                " s)");
  if (c.record_every < 1) throw std::invalid_argument("record_every must be >= 1");
  if (c.theta_delay < 1 || c.theta_delay > 400000)
    throw std::invalid_argument("estimator.theta_delay = " + std::to_string(c.theta_delay) +
                                " samples is out of range [1, 400000]");
  // theta_c in flight between mapping and valid_from must fit the core's queue.
  const long in_flight = c.theta_delay / std::max(1, c.estimator.map_every) + 1;
  if (in_flight > static_cast<long>(loop::ClosedLoop::kThetaQueue))
    throw std::invalid_argument("estimator.theta_delay / map_every = " + std::to_string(in_flight - 1) +
                                " theta_c in flight exceeds " + std::to_string(loop::ClosedLoop::kThetaQueue - 1) +
                                ": shorten theta_delay or map less often");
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

twin::TwinParams twin_params(const SimConfig& cfg) {
  const loop::RunSpec& e = cfg.experiment;
  twin::TwinParams tp = cfg.twin;
  tp.fs_hz = cfg.estimator.spec.fs;
  tp.fc_hz = cfg.estimator.spec.omega_c / (2.0 * M_PI);
  tp.before = e.payload_at_start ? control::table1::kWithPayload : control::table1::kWithoutPayload;
  tp.after = control::table1::kWithPayload;
  tp.change_time_s = (!e.payload_at_start && (e.unlimited() || e.change_time_s < e.duration_s))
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
  const loop::RunSpec& e = cfg.experiment;
  const twin::TwinParams tp = twin_params(cfg);
  twin::DigitalTwin plant(tp);

  const control::DesignSpec& spec = cfg.estimator.spec;
  const double h = 1.0 / spec.fs;
  const control::PlantParameters theta0 = loop::initial_estimate(e);
  estimation::Estimator est(estimator_config(cfg), theta0);
  est.set_adapting(e.adapt);
  loop::ClosedLoop core(core_config(cfg), theta0);
  const double wn = core.omega_n();
  std::uint64_t seq = est.theta_c_sequence();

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

  double u_prev = 0.0;
  const std::uint64_t progress_every = std::max<std::uint64_t>(1, n / 100);
  const double y_bound = 10.0 * e.amplitude_um + 10.0;
  loop::LoopSample s;
  loop::TrackingGuard guard(cfg.guard, spec.fs);

  for (std::uint64_t k = 0; k < n; ++k) {
    const double t = static_cast<double>(k) * h;
    const double y = plant.read_adc();
    const loop::TickResult tick = core.tick(k, y, s);
    if (tick != loop::TickResult::kOk) {
      res.diverged = true;
      res.diverged_what = std::string("loop: ") + loop::to_string(tick);
      res.diverged_at_s = t;
      break;
    }
    const double u = s.u;
    plant.write_dac(u);
    (void)est.step(u_prev, y);
    if (est.theta_c_sequence() != seq) {
      seq = est.theta_c_sequence();
      // theta_c mapped at sample k applies from k + D, as valid_from in the services.
      if (!core.offer({seq, k + static_cast<std::uint64_t>(cfg.theta_delay), 0, control::to_scaled(est.theta_c(), wn)}))
        throw std::logic_error("theta_c queue full (validate() bounds theta_delay / map_every)");
    }
    u_prev = u;
    if (plant.saturated()) ++res.saturated_samples;
    if (const loop::GuardTrip trip = guard.check(y, s.ym, plant.saturated()); trip != loop::GuardTrip::kNone) {
      res.diverged = true;
      res.diverged_what = std::string("loop guard: ") + loop::to_string(trip) + " (" + std::to_string(guard.value()) + ")";
      res.diverged_at_s = t;
      break;
    }

    const control::PlantParameters th = est.estimate();
    const double yp = plant.true_position();
    if (estimation::out_of_bounds(th)) {
      res.diverged = true;
      res.diverged_what = "estimator: theta_hat = [" + std::to_string(th.b0) + ", " + std::to_string(th.a1) + ", " +
                          std::to_string(th.a0) + "]";
      res.diverged_at_s = t;
      break;
    }
    if (!std::isfinite(yp) || std::abs(yp) > y_bound) {
      res.diverged = true;
      res.diverged_what = "loop: stage position " + std::to_string(yp) + " um (bound " + std::to_string(y_bound) + " um)";
      res.diverged_at_s = t;
      break;
    }
    metrics.add(k, s.r, s.ym, y);
    const int seg = (res.has_change && k >= k_change) ? 1 : 0;
    stats.add(th, seg, (seg == 0 && k >= before_window && k < k_change) || (seg == 1 && k >= last_second),
              plant.amplifier_voltage(), k >= last_second);
    if (k % static_cast<std::uint64_t>(cfg.record_every) == 0) {
      tr.t.push_back(t);
      tr.r.push_back(s.r);
      tr.ym.push_back(s.ym);
      tr.y_true.push_back(yp);
      tr.y.push_back(y);
      tr.u.push_back(u);
      tr.b0.push_back(th.b0);
      tr.a1.push_back(th.a1);
      tr.a0.push_back(th.a0);
    }
    if (progress && k % progress_every == 0) progress(static_cast<double>(k) / static_cast<double>(n));
  }
  res.samples = stats.b0.size();
  res.theta_c_updates = est.theta_c_sequence();
  res.refusals = est.refusals();
  res.last_refusal = est.refusals() ? est.last_refusal_reason() : "";
  res.final_estimate = est.estimate();
  // The last second of a complete run; the samples that ran when it diverged.
  res.tracking = res.diverged ? metrics.whole_run() : metrics.final_window();
  stats.finish(res, tp, h, k_change);
  if (progress) progress(1.0);
  return res;
}

}  // namespace nanomrac::sim
