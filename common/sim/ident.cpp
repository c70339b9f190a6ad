#include "sim/ident.hpp"

#include <cmath>
#include <limits>
#include <stdexcept>

#include "control/mrc_design.hpp"

namespace nanomrac::sim {
namespace {

constexpr double kPi = 3.14159265358979323846;
using control::format_number;

/// The ADC's range in um, or infinity (the ideal twin has none).
double adc_span_um(const twin::TwinParams& t) {
  return t.mode == twin::TwinParams::Mode::kIdeal ? std::numeric_limits<double>::infinity() : t.adc_range_v / t.sensor_gain_v_per_um;
}

/// A clipped ADC measures a wrong response: refused, naming the sample and the range.
void check_clipping(const std::vector<double>& y, const twin::TwinParams& t, const std::string& what) {
  const double span = adc_span_um(t);
  for (std::size_t k = 0; k < y.size(); ++k)
    if (std::abs(y[k]) >= span * (1.0 - 1e-4))
      throw std::runtime_error(what + ": the ADC clipped at y = " + format_number(y[k]) + " um (" + format_number(k / t.fs_hz) +
                               " s): its range is +-" + format_number(span) + " um (twin.sensor_gain = " +
                               format_number(t.sensor_gain_v_per_um) + " V/um); a smaller amplitude or offset, or a smaller sensor gain");
}

}  // namespace

std::complex<double> twin_linear_response(const twin::TwinParams& t, bool payload, double f_hz) {
  ident::Model m;
  m.stage = payload ? t.after : t.before;
  if (t.mode == twin::TwinParams::Mode::kTwin)
    for (const twin::VibrationMode& v : {t.mode2, t.mode3})
      if (v.dc_gain_um_per_v != 0.0) m.modes.push_back({v.f_hz, v.zeta, v.dc_gain_um_per_v});
  m.fc_hz = t.fc_hz;
  m.fs = t.fs_hz;
  std::complex<double> h = ident::model_response(m, f_hz);
  if (t.mode == twin::TwinParams::Mode::kTwin) {
    std::complex<double> creep = 1.0;
    const std::complex<double> s(0.0, 2.0 * kPi * f_hz);
    for (int j = 0; j < t.hysteresis.creep_terms; ++j)
      creep += t.hysteresis.creep_weight[static_cast<std::size_t>(j)] / (t.hysteresis.creep_tau_s[static_cast<std::size_t>(j)] * s + 1.0);
    h *= creep;
  }
  return h;
}

loop::RunSpec identification_run(const IdentConfig& c) {
  loop::RunSpec e = c.sim.experiment;
  e.name = "stationary-1";  // no payload change: the run's base, and a preset lab.proto's wire names
  e.reference = loop::ReferenceKind::kExcitation;
  e.excitation = c.excitation;
  e.open_loop = !c.closed_loop;
  e.payload_at_start = c.payload;
  e.change_time_s = std::numeric_limits<double>::infinity();
  e.adapt = false;  // closed loop: theta_c fixed at the initial estimate while the stage is measured
  return e;
}

namespace {

/// The run and its measured response (no fit).
IdentResult measure(const IdentConfig& c, const std::function<void(double)>& progress, const std::string& what) {
  SimConfig s = c.sim;
  s.experiment = identification_run(c);
  s.record_every = 1;
  const twin::TwinParams tp = twin_params(s);
  IdentResult r;
  ident::ExcitationSpec xs = s.experiment.excitation;
  xs.fs = s.estimator.spec.fs;
  r.excitation = ident::make_excitation(xs);
  r.truth = c.payload ? tp.after : tp.before;
  // The run as the loop service runs it (sim::run: its run core, its guard, the estimator
  // beside it, whose estimates an identification does not use).
  const SimResult run = sim::run(s, [&](double f) {
    if (progress) progress(0.95 * f);
  });
  if (run.diverged && run.diverged_what.rfind("loop: ", 0) == 0)
    throw std::runtime_error(what + " ended at " + format_number(run.diverged_at_s) + " s: " + run.diverged_what.substr(6) +
                             " (a smaller amplitude or offset)");
  r.u = run.trace.u;
  r.y = run.trace.y;
  check_clipping(r.y, tp, what);
  r.response = ident::estimate_response(r.excitation, r.u, r.y);
  return r;
}

}  // namespace

IdentResult identify(const IdentConfig& c, const std::function<void(double)>& progress) {
  IdentResult r = measure(c, progress, "the identification run");
  const twin::TwinParams tp = twin_params(c.sim);
  ident::FitOptions fo = c.fit;
  if (!(fo.fc_hz > 0.0)) fo.fc_hz = tp.fc_hz;
  if (!(fo.fs > 0.0)) fo.fs = tp.fs_hz;
  r.fit = ident::fit_response(r.response, fo);
  if (progress) progress(1.0);
  return r;
}

ident::ExcitationSpec sweep_excitation(const ident::ExcitationSpec& base, double amplitude_v, double f_hz, int cycles,
                                       double settle_s) {
  ident::ExcitationSpec xs = base;
  xs.kind = ident::ExcitationKind::kSine;
  xs.amplitude = amplitude_v;
  xs.f_lo_hz = f_hz;
  xs.f_hi_hz = f_hz * (1.0 + 1e-9);  // one frequency: the band's edges a hair apart
  xs.lines = 1;
  xs.cycles = cycles;
  xs.settle_s = settle_s;
  return xs;
}

std::vector<GainPoint> gain_sweep(const IdentConfig& c, const std::vector<double>& amplitudes_v, double f_hz, int cycles,
                                  double settle_s) {
  if (amplitudes_v.empty()) throw std::invalid_argument("the sweep has no amplitude");
  std::vector<GainPoint> out;
  for (double a : amplitudes_v) {
    if (!out.empty() && !(a > out.back().amplitude_v))
      throw std::invalid_argument("sweep amplitude " + format_number(a) + " V: the amplitudes must ascend");
    // Each amplitude a run of its own (the twin's hysteresis from rest), as a new measurement.
    IdentConfig one = c;
    one.closed_loop = false;
    one.excitation = sweep_excitation(c.excitation, a, f_hz, cycles, settle_s);
    const IdentResult r = measure(one, {}, "the sweep's run at " + format_number(a) + " V");
    if (r.response.h.empty()) throw std::runtime_error("the sweep's run at " + format_number(a) + " V measured no line");
    GainPoint p;
    p.amplitude_v = a;
    p.gain_um_per_v = std::abs(r.response.h[0]);
    p.coherence = r.response.coherence[0];
    out.push_back(p);
  }
  for (GainPoint& p : out) p.relative_change = p.gain_um_per_v / out.front().gain_um_per_v - 1.0;
  return out;
}

}  // namespace nanomrac::sim
