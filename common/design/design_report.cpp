#include "design/design_report.hpp"

#include <algorithm>
#include <cmath>
#include <numbers>
#include <stdexcept>
#include <string>

namespace nanomrac::design {

using nlohmann::json;

namespace {
json opt_json(const std::optional<double>& v) { return v ? json(*v) : json(nullptr); }
}  // namespace

control::UncertaintyModel DesignQuery::uncertainty() const {
  control::UncertaintyModel u;
  u.gain_increase = gain_increase;
  u.gain_decrease = gain_decrease;
  u.payload_change = payload_change;
  return u;
}

void validate(const DesignQuery& q) {
  control::validate(q.plant);
  control::validate(q.spec());
  control::validate(q.uncertainty());
}

DesignAnalysis analyse(const DesignQuery& in) {
  const control::DesignSpec spec = in.spec();
  control::MrcDesign design;
  try {
    design = control::design_mrc(in.plant, spec);
  } catch (const std::invalid_argument&) {
    throw;
  } catch (const std::runtime_error& e) {
    throw std::invalid_argument(std::string(e.what()) + " for b0, a1, a0 = " + std::to_string(in.plant.b0) + ", " +
                                std::to_string(in.plant.a1) + ", " + std::to_string(in.plant.a0));
  }
  control::NominalLoop loop(in.plant, spec, design.theta);
  control::LoopReport report = control::analyse(loop, in.uncertainty());
  DesignQuery with_payload = in;
  with_payload.payload_change = true;
  control::AnalysisOptions lean;
  lean.compute_poles = false;
  lean.compute_t = false;
  control::LoopReport payload_report = control::analyse(loop, with_payload.uncertainty(), lean);
  return DesignAnalysis{design, std::move(report), std::move(payload_report), std::move(loop)};
}

json to_json(const DesignQuery& in, const DesignAnalysis& a) {
  const auto& t = a.design.theta;
  const auto& r = a.report;
  json poles = json::array();
  for (const auto& p : r.closed_loop_poles) poles.push_back({p.real(), p.imag()});
  const control::UncertaintyModel u = in.uncertainty();
  json payload = json::array();
  for (const auto& p : control::payload_change_of(in.plant)) payload.push_back({{"b0", p.b0}, {"a1", p.a1}, {"a0", p.a0}});
  json j;
  j["units"] = {{"position", "um"}, {"voltage", "V"}, {"time", "s"}, {"frequency", "Hz"}, {"poles", "rad/s"}};
  j["plant"] = {{"b0", in.plant.b0}, {"a1", in.plant.a1}, {"a0", in.plant.a0},
                {"dc_gain_um_per_v", in.plant.dc_gain()}, {"f0_hz", in.plant.f0_hz()}, {"zeta", in.plant.zeta()},
                {"kp", control::design_plant_gain(in.plant, in.spec().omega_c)}};
  j["design"] = {{"fc_hz", in.fc_hz}, {"fm_hz", in.fm_hz}, {"fl_hz", in.fl_hz}, {"fs_hz", in.fs_hz}};
  j["theta1"] = t.theta1;
  j["theta2"] = t.theta2;
  j["theta3"] = t.theta3;
  j["c0"] = t.c0;
  j["theta_order"] = "theta1, theta2: coefficients of s^5 ... s^0 (alpha(s)); u is the integrator input";
  j["sylvester"] = {{"size", control::kSylvesterSize}, {"omega_n", a.design.omega_n},
                    {"relative_residual", a.design.residual}, {"condition_number", a.design.condition},
                    {"bezout_relative_residual", a.design.bezout_residual}};
  j["sensitivity"] = {{"bandwidth_hz", opt_json(r.s_bandwidth_hz)}, {"peak", r.s_peak.value},
                      {"peak_db", 20.0 * std::log10(r.s_peak.value)}, {"peak_hz", r.s_peak.f_hz}};
  j["complementary"] = {{"bandwidth_hz", opt_json(r.t_bandwidth_hz)}, {"peak", r.t_peak.value},
                        {"peak_hz", r.t_peak.f_hz},
                        {"max_relative_deviation_from_wm", r.max_relative_deviation_from_wm},
                        {"deviation_band_hz", {1.0, std::min(20000.0, in.fs_hz / 2.0)}}};
  j["closed_loop_poles"] = poles;
  j["stable"] = r.stable;
  j["robustness"] = {
      {"margin", r.robustness.value},
      {"margin_hz", r.robustness.f_hz},
      {"satisfied", r.robustness_satisfied},
      {"weight", {{"gain_range", {1.0 - u.gain_decrease, 1.0 + u.gain_increase}},
                  {"payload_change", in.payload_change},
                  {"definition", "|delta_m| = max over stages and gains of |g Gm_c/Gm - 1| (docs/design.md)"}}},
      {"with_payload_change",
       {{"margin", a.payload_report.robustness.value},
        {"margin_hz", a.payload_report.robustness.f_hz},
        {"satisfied", a.payload_report.robustness_satisfied},
        {"stages", payload},
        {"definition", control::is_table1_case(in.plant)
                           ? "the other Table I case"
                           : "the Table I payload change scaled to this stage: b0, a1, a0 x and / the ratios of "
                             "Table I case 2 to case 1 (docs/design.md)"}}}};
  return j;
}


std::vector<BodePoint> bode(const DesignAnalysis& a, double f_lo_hz, double f_hi_hz, int n) {
  std::vector<BodePoint> out;
  out.reserve(static_cast<std::size_t>(std::max(n, 0)));
  for (double hz : control::log_space(f_lo_hz, f_hi_hz, n)) {
    const control::Complex s(0.0, 2.0 * std::numbers::pi * hz);
    out.push_back({hz, a.loop.T(s), a.loop.S(s), a.loop.Wm(s)});
  }
  return out;
}

}  // namespace nanomrac::design
