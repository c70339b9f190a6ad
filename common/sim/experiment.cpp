#include "sim/experiment.hpp"

#include <algorithm>
#include <deque>
#include <utility>
#include <cmath>
#include <stdexcept>

#include "control/harmonic_feedforward.hpp"
#include "control/linear_bs3.hpp"
#include "control/mrc_law.hpp"
#include "control/state_space.hpp"

namespace nanomrac::sim {

ExperimentSpec preset(const std::string& name) {
  const double inf = std::numeric_limits<double>::infinity();
  if (name == "payload-step") return {name, false, 3.0, 50.0, 10.0, 5.0};
  if (name == "stationary-1") return {name, false, 3.0, 50.0, 10.0, inf};
  if (name == "stationary-2") return {name, true, 3.0, 50.0, 10.0, inf};
  if (name == "stationary-3") return {name, true, 6.0, 50.0, 10.0, inf};
  throw std::invalid_argument("experiment '" + name +
                              "' is unknown (allowed: payload-step, stationary-1, stationary-2, stationary-3)");
}

double triangle(double t, double a, double f) noexcept {
  const double ph = t * f - std::floor(t * f);
  return a * (ph < 0.25 ? 4.0 * ph : ph < 0.75 ? 2.0 - 4.0 * ph : 4.0 * ph - 4.0);
}

void validate(const SimConfig& c) {
  const ExperimentSpec& e = c.experiment;
  if (!(e.duration_s > 0.0) || !std::isfinite(e.duration_s) || e.duration_s > 3600.0)
    throw std::invalid_argument("duration = " + std::to_string(e.duration_s) + " s is out of range (0, 3600]");
  if (!(e.amplitude_um > 0.0) || !std::isfinite(e.amplitude_um))
    throw std::invalid_argument("reference amplitude must be finite and > 0 um");
  if (!(e.fr_hz > 0.0) || !std::isfinite(e.fr_hz))
    throw std::invalid_argument("reference frequency must be finite and > 0 Hz");
  if (!(c.initial_estimate_scale > 0.0) || !std::isfinite(c.initial_estimate_scale) || c.initial_estimate_scale > 10.0)
    throw std::invalid_argument("initial estimate scale = " + std::to_string(c.initial_estimate_scale) +
                                " is out of range (0, 10]");
  if (c.record_every < 1) throw std::invalid_argument("record_every must be >= 1");
  if (c.theta_delay < 1 || c.theta_delay > 400000)
    throw std::invalid_argument("theta_delay = " + std::to_string(c.theta_delay) + " samples is out of range [1, 400000]");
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
  const ExperimentSpec& e = cfg.experiment;
  twin::TwinParams tp = cfg.twin;
  tp.fs_hz = cfg.estimator.spec.fs;
  tp.fc_hz = cfg.estimator.spec.omega_c / (2.0 * M_PI);
  tp.before = e.payload_at_start ? control::table1::kWithPayload : control::table1::kWithoutPayload;
  tp.after = control::table1::kWithPayload;
  tp.change_time_s = (!e.payload_at_start && e.change_time_s < e.duration_s) ? e.change_time_s
                                                                             : std::numeric_limits<double>::infinity();
  return tp;
}

control::PlantParameters initial_estimate(const SimConfig& cfg) {
  const control::PlantParameters nominal = control::table1::kWithoutPayload;
  const double s0 = cfg.initial_estimate_scale;
  return cfg.initial_estimate ? *cfg.initial_estimate
                              : control::PlantParameters{s0 * nominal.b0, s0 * nominal.a1, s0 * nominal.a0};
}

SimResult run(const SimConfig& cfg, const std::function<void(double)>& progress) {
  validate(cfg);
  const ExperimentSpec& e = cfg.experiment;
  const twin::TwinParams tp = twin_params(cfg);
  twin::DigitalTwin plant(tp);

  const control::DesignSpec& spec = cfg.estimator.spec;
  const double h = 1.0 / spec.fs;
  const control::PlantParameters nominal = control::table1::kWithoutPayload;
  estimation::Estimator est(cfg.estimator, initial_estimate(cfg));

  const double wn = spec.omega_n();
  control::ScaledTheta slots[2] = {control::to_scaled(est.theta_c(), wn), {}};
  int slot = 0;
  control::MrcLaw law(control::OutputFilter::from_spec(spec), h, &slots[0]);
  if (cfg.anti_windup && tp.mode == twin::TwinParams::Mode::kTwin) {
    const double lim = std::min(tp.dac_range_v * tp.amp_gain, tp.amp_limit_v);
    law.set_output_limits(-lim, lim, true);
  }
  std::uint64_t seq = est.theta_c_sequence();
  // theta_c mapped at sample k applies from k + D, as valid_from in the services.
  std::deque<std::pair<std::uint64_t, control::ThetaC>> pending;

  // Reference model, integrated like the law (BS3, r held over the sample).
  const control::StateSpace wm = control::realize(control::reference_model(spec).Wm());
  const control::LinearBs3 wm_step(wm.A, wm.B, h);
  Eigen::VectorXd xm = Eigen::VectorXd::Zero(wm.order());
  std::optional<control::HarmonicFeedforward> hff;
  if (cfg.harmonics > 0)
    hff.emplace(e.fr_hz, cfg.harmonics, cfg.harmonic_rate, control::reference_model(spec).Wm(), h, cfg.harmonic_first);

  const std::uint64_t n = static_cast<std::uint64_t>(std::llround(e.duration_s * spec.fs));
  const std::uint64_t k_change = std::isinf(tp.change_time_s)
                                     ? n
                                     : static_cast<std::uint64_t>(std::llround(tp.change_time_s * spec.fs));
  const std::uint64_t last_second = n > static_cast<std::uint64_t>(spec.fs) ? n - static_cast<std::uint64_t>(spec.fs) : 0;
  const std::uint64_t before_window = k_change > static_cast<std::uint64_t>(spec.fs) ? k_change - static_cast<std::uint64_t>(spec.fs) : 0;

  SimResult res;
  res.has_change = k_change < n;
  Trace& tr = res.trace;
  const std::size_t cap = static_cast<std::size_t>(n / cfg.record_every + 1);
  for (auto* v : {&tr.t, &tr.r, &tr.ym, &tr.yp, &tr.y, &tr.u, &tr.b0, &tr.a1, &tr.a0}) v->reserve(cap);
  // Full-rate estimate history for the convergence times (1/record_every would blur them).
  std::vector<double> tb0, ta1, ta0;
  tb0.reserve(n);
  ta1.reserve(n);
  ta0.reserve(n);

  double u_prev = 0.0, sse = 0.0, ssr = 0.0, emax = 0.0, ymmax = 0.0;
  double ua_min[2] = {1e300, 1e300}, ua_max[2] = {-1e300, -1e300};
  double mb0 = 0, ma1 = 0, ma0 = 0;
  std::uint64_t nlast = 0;
  const std::uint64_t progress_every = std::max<std::uint64_t>(1, n / 100);
  const double y_bound = 10.0 * e.amplitude_um + 10.0;

  for (std::uint64_t k = 0; k < n; ++k) {
    const double t = static_cast<double>(k) * h;
    const double y = plant.read_adc();
    const double r = triangle(t, e.amplitude_um, e.fr_hz);
    const double ym = wm.C.row(0).dot(xm);
    while (!pending.empty() && pending.front().first <= k) {
      slots[slot ^ 1] = control::to_scaled(pending.front().second, wn);
      slot ^= 1;
      law.set_theta(&slots[slot]);
      pending.pop_front();
    }
    const double r_law = hff ? r + hff->step(y - ym) : r;
    const double u = law.step(r_law, y);
    plant.write_dac(u);
    wm_step.step(xm, &r);
    (void)est.step(u_prev, y);
    if (est.theta_c_sequence() != seq) {
      seq = est.theta_c_sequence();
      pending.emplace_back(k + static_cast<std::uint64_t>(cfg.theta_delay), est.theta_c());
    }
    u_prev = u;
    if (plant.saturated()) ++res.saturated_samples;

    const control::PlantParameters th = est.estimate();
    const double yp = plant.true_position();
    if (!std::isfinite(th.b0) || !std::isfinite(th.a1) || !std::isfinite(th.a0) ||
        std::abs(th.b0) > 1e3 * nominal.b0 || std::abs(th.a0) > 1e3 * nominal.a0 || std::abs(th.a1) > 1e6) {
      res.diverged = true;
      res.diverged_what = "estimator: theta_hat = [" + std::to_string(th.b0) + ", " + std::to_string(th.a1) + ", " +
                          std::to_string(th.a0) + "]";
      res.diverged_at_s = t;
      break;
    }
    if (!std::isfinite(y) || !std::isfinite(u) || !std::isfinite(yp) || std::abs(yp) > y_bound) {
      res.diverged = true;
      res.diverged_what = "loop: stage position " + std::to_string(yp) + " um (bound " + std::to_string(y_bound) + " um)";
      res.diverged_at_s = t;
      break;
    }
    tb0.push_back(th.b0);
    ta1.push_back(th.a1);
    ta0.push_back(th.a0);
    const int seg = (res.has_change && k >= k_change) ? 1 : 0;
    if ((seg == 0 && k >= before_window && k < k_change) || (seg == 1 && k >= last_second)) {
      ua_min[seg] = std::min(ua_min[seg], plant.amplifier_voltage());
      ua_max[seg] = std::max(ua_max[seg], plant.amplifier_voltage());
    }
    if (k >= last_second) {
      const double err = y - ym;
      sse += err * err;
      ssr += r * r;
      emax = std::max(emax, std::abs(err));
      ymmax = std::max(ymmax, std::abs(ym));
      mb0 += th.b0;
      ma1 += th.a1;
      ma0 += th.a0;
      ++nlast;
    }
    if (k % static_cast<std::uint64_t>(cfg.record_every) == 0) {
      tr.t.push_back(t);
      tr.r.push_back(r);
      tr.ym.push_back(ym);
      tr.yp.push_back(yp);
      tr.y.push_back(y);
      tr.u.push_back(u);
      tr.b0.push_back(th.b0);
      tr.a1.push_back(th.a1);
      tr.a0.push_back(th.a0);
    }
    if (progress && k % progress_every == 0) progress(static_cast<double>(k) / static_cast<double>(n));
  }
  res.samples = tb0.size();
  res.theta_c_updates = est.theta_c_sequence();
  res.refusals = est.refusals();
  res.last_refusal = est.refusals() ? control::to_string(est.last_refusal()) : "";
  res.final_estimate = est.estimate();
  if (nlast > 0) {
    res.mean_last_second = {mb0 / nlast, ma1 / nlast, ma0 / nlast};
    res.tracking.rmse_um = std::sqrt(sse / nlast);
    res.tracking.rmse_rel = res.tracking.rmse_um / std::sqrt(ssr / nlast);
    res.tracking.max_err_um = emax;
    res.tracking.max_err_rel = emax / ymmax;
  }
  // Truth: Table I (ideal) or the twin's effective values at the measured amplitude.
  res.amplitude_before_v = ua_max[0] > ua_min[0] ? 0.5 * (ua_max[0] - ua_min[0]) : 0.0;
  res.amplitude_after_v = ua_max[1] > ua_min[1] ? 0.5 * (ua_max[1] - ua_min[1]) : 0.0;
  res.truth_before = effective_parameters(tp, tp.before, res.amplitude_before_v);
  res.truth_after = effective_parameters(tp, tp.after, res.amplitude_after_v);
  const std::size_t m = tb0.size();
  const std::size_t kc = std::min<std::size_t>(m, static_cast<std::size_t>(k_change));
  res.convergence.b0 = settle_time(h, tb0, 0, kc, res.truth_before.b0);
  res.convergence.a1 = settle_time(h, ta1, 0, kc, res.truth_before.a1);
  res.convergence.a0 = settle_time(h, ta0, 0, kc, res.truth_before.a0);
  if (res.has_change) {
    res.convergence_after_change.b0 = settle_time(h, tb0, kc, m, res.truth_after.b0);
    res.convergence_after_change.a1 = settle_time(h, ta1, kc, m, res.truth_after.a1);
    res.convergence_after_change.a0 = settle_time(h, ta0, kc, m, res.truth_after.a0);
  }
  if (progress) progress(1.0);
  return res;
}

}  // namespace nanomrac::sim
