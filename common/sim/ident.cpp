#include "sim/ident.hpp"

#include <cmath>
#include <limits>
#include <stdexcept>

#include "control/mrc_design.hpp"
#include "loop/closed_loop.hpp"
#include "loop/guard.hpp"
#include "scan/trajectory.hpp"

namespace nanomrac::sim {
namespace {

constexpr double kPi = 3.14159265358979323846;
using control::format_number;

SimConfig twin_config(const IdentConfig& c) {
  SimConfig s = c.sim;
  s.experiment.payload_at_start = c.payload;
  s.experiment.change_time_s = std::numeric_limits<double>::infinity();
  return s;
}

std::string trip_text(loop::GuardTrip t, double value) {
  switch (t) {
    case loop::GuardTrip::kTrackingError: return "the tracking error |y - y_m| = " + format_number(value) + " um stayed over its bound";
    case loop::GuardTrip::kPosition: return "the position |y| = " + format_number(value) + " um is over its bound (loop.guard.max_position_um)";
    case loop::GuardTrip::kSaturation: return "the DAC saturated for " + format_number(value) + " ms (loop.guard.max_saturation_ms)";
    case loop::GuardTrip::kNone: break;
  }
  return "";
}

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

IdentResult identify(const IdentConfig& c, const std::function<void(double)>& progress) {
  validate(c.sim);
  const SimConfig s = twin_config(c);
  const twin::TwinParams tp = twin_params(s);
  ident::ExcitationSpec xs = c.excitation;
  xs.fs = tp.fs_hz;
  IdentResult r;
  r.excitation = ident::make_excitation(xs);
  const ident::Excitation& x = r.excitation;
  r.truth = c.payload ? tp.after : tp.before;
  twin::DigitalTwin plant(tp);
  loop::GuardLimits g = s.guard;
  if (!c.closed_loop) g.max_error_um = 0.0;  // no y_m in open loop
  loop::TrackingGuard guard(g, tp.fs_hz);
  const std::size_t n = x.x.size();
  r.u.reserve(n);
  r.y.reserve(n);
  const std::size_t every = std::max<std::size_t>(1, n / 100);
  auto trip = [&](loop::GuardTrip t, std::uint64_t k) {
    r.tripped = true;
    r.trip = trip_text(t, guard.value());
    r.trip_at_s = static_cast<double>(k) / tp.fs_hz;
  };
  if (!c.closed_loop) {
    for (std::size_t k = 0; k < n; ++k) {
      const double y = plant.read_adc();
      if (const auto t = guard.check(y, y, plant.saturated()); t != loop::GuardTrip::kNone) {
        trip(t, k);
        break;
      }
      r.u.push_back(x.x[k]);
      r.y.push_back(y);
      plant.write_dac(x.x[k]);
      if (progress && k % every == 0) progress(static_cast<double>(k) / static_cast<double>(n));
    }
  } else {
    if (n > scan::kMaxTablePoints)
      throw std::invalid_argument("the closed-loop excitation has " + std::to_string(n) + " samples; a reference table holds at most " +
                                  std::to_string(scan::kMaxTablePoints) + " (fewer periods, lines or cycles)");
    scan::TrajectorySpec ts;
    ts.fs = tp.fs_hz;
    ts.axes = 1;
    ts.start_um[0] = 0.0;
    ts.waves[0].kind = scan::WaveKind::kTable;
    ts.waves[0].table.points_um = x.x;
    ts.travel[0] = {-s.guard.max_position_um, s.guard.max_position_um};
    const scan::Trajectory traj(ts);
    loop::CoreConfig cc = core_config(s);
    cc.trajectory = &traj;
    cc.axis = 0;
    loop::ClosedLoop core(cc, loop::initial_estimate(s.experiment));
    const std::uint64_t lead = traj.lead_in(), total = lead + n;
    loop::LoopSample ls;
    for (std::uint64_t k = 0; k < total; ++k) {
      const double y = plant.read_adc();
      if (core.tick(k, y, ls) != loop::TickResult::kOk) {
        r.tripped = true;
        r.trip = "the loop's signal is not finite";
        r.trip_at_s = static_cast<double>(k) / tp.fs_hz;
        break;
      }
      if (k >= lead) {
        r.u.push_back(ls.u);
        r.y.push_back(y);
      }
      plant.write_dac(ls.u);
      if (const auto t = guard.check(y, ls.ym, plant.saturated()); t != loop::GuardTrip::kNone) {
        trip(t, k);
        break;
      }
      if (progress && k % every == 0) progress(static_cast<double>(k) / static_cast<double>(total));
    }
  }
  if (r.tripped)
    throw std::runtime_error("the identification run ended at " + format_number(r.trip_at_s) + " s: " + r.trip +
                             " (a smaller amplitude or offset)");
  check_clipping(r.y, tp, "the identification run");
  r.response = ident::estimate_response(x, r.u, r.y);
  ident::FitOptions fo = c.fit;
  if (!(fo.fc_hz > 0.0)) fo.fc_hz = tp.fc_hz;
  if (!(fo.fs > 0.0)) fo.fs = tp.fs_hz;
  r.fit = ident::fit_response(r.response, fo);
  if (progress) progress(1.0);
  return r;
}

std::vector<GainPoint> gain_sweep(const IdentConfig& c, const std::vector<double>& amplitudes_v, double f_hz, int cycles,
                                  double settle_s) {
  if (amplitudes_v.empty()) throw std::invalid_argument("the sweep has no amplitude");
  const SimConfig s = twin_config(c);
  const twin::TwinParams tp = twin_params(s);
  std::vector<GainPoint> out;
  for (double a : amplitudes_v) {
    if (!out.empty() && !(a > out.back().amplitude_v))
      throw std::invalid_argument("sweep amplitude " + format_number(a) + " V: the amplitudes must ascend");
    ident::ExcitationSpec xs;
    xs.kind = ident::ExcitationKind::kSine;
    xs.amplitude = a;
    xs.offset = c.excitation.offset;
    xs.f_lo_hz = f_hz;
    xs.f_hi_hz = f_hz * (1.0 + 1e-9);
    xs.fs = tp.fs_hz;
    xs.lines = 1;
    xs.cycles = cycles;
    xs.settle_s = settle_s;
    const ident::Excitation x = ident::make_excitation(xs);
    // Each amplitude on a fresh twin (its hysteresis from rest), as a new measurement.
    twin::DigitalTwin plant(tp);
    loop::GuardLimits g = s.guard;
    g.max_error_um = 0.0;
    loop::TrackingGuard guard(g, tp.fs_hz);
    std::vector<double> u, y;
    u.reserve(x.x.size());
    y.reserve(x.x.size());
    for (std::size_t k = 0; k < x.x.size(); ++k) {
      const double yk = plant.read_adc();
      if (const auto t = guard.check(yk, yk, plant.saturated()); t != loop::GuardTrip::kNone)
        throw std::runtime_error("the sweep's run at " + format_number(a) + " V ended at " + format_number(k / tp.fs_hz) +
                                 " s: " + trip_text(t, guard.value()) + " (a smaller largest amplitude)");
      u.push_back(x.x[k]);
      y.push_back(yk);
      plant.write_dac(x.x[k]);
    }
    check_clipping(y, tp, "the sweep's run at " + format_number(a) + " V");
    const ident::FrequencyResponse fr = ident::estimate_response(x, u, y);
    if (fr.h.empty()) throw std::runtime_error("the sweep's run at " + format_number(a) + " V measured no line");
    GainPoint p;
    p.amplitude_v = a;
    p.gain_um_per_v = std::abs(fr.h[0]);
    p.coherence = fr.coherence[0];
    out.push_back(p);
  }
  for (GainPoint& p : out) p.relative_change = p.gain_um_per_v / out.front().gain_um_per_v - 1.0;
  return out;
}

}  // namespace nanomrac::sim
