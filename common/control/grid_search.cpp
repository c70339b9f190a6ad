#include "control/grid_search.hpp"

#include <algorithm>
#include <cmath>
#include <limits>
#include <stdexcept>
#include <string>

namespace nanomrac::control {

std::vector<double> GridAxis::values() const {
  std::vector<double> v;
  for (double f = lo_hz; f <= hi_hz * (1.0 + 1e-12); f += step_hz) v.push_back(f);
  return v;
}

void validate(const GridSpec& g) {
  auto check = [&](const char* name, const GridAxis& a) {
    if (!(a.lo_hz > 0.0) || !(a.hi_hz >= a.lo_hz) || !(a.step_hz > 0.0) || !std::isfinite(a.hi_hz))
      throw std::invalid_argument(std::string("grid axis ") + name + " = [" + std::to_string(a.lo_hz) + ", " +
                                  std::to_string(a.hi_hz) + "] step " + std::to_string(a.step_hz) +
                                  " Hz is invalid: need 0 < lo <= hi and step > 0");
    if (a.hi_hz >= g.fs / 2.0)
      throw std::invalid_argument(std::string("grid axis ") + name + " upper end " + std::to_string(a.hi_hz) +
                                  " Hz must be below the Nyquist frequency " + std::to_string(g.fs / 2.0) + " Hz");
  };
  check("fm", g.fm);
  if (!g.tie_fm_fl) check("fl", g.fl);
  check("fc", g.fc);
  // Bounded work: each axis at most 10 000 points, the grid at most 100 000 triples
  // (about a minute here; the untied default grid is 4394).
  auto points = [](const GridAxis& a) { return std::floor((a.hi_hz - a.lo_hz) / a.step_hz) + 1.0; };
  for (const auto& [name, a] : {std::pair<const char*, const GridAxis*>{"fm", &g.fm}, {"fl", &g.fl}, {"fc", &g.fc}})
    if ((std::string(name) != "fl" || !g.tie_fm_fl) && points(*a) > 1e4)
      throw std::invalid_argument(std::string("grid axis ") + name + ": " + format_number(points(*a)) +
                                  " points is out of range [1, 10000] (a larger step)");
  const double triples = points(g.fm) * (g.tie_fm_fl ? 1.0 : points(g.fl)) * points(g.fc);
  if (triples > 1e5)
    throw std::invalid_argument("grid: " + format_number(triples) +
                                " triples is out of range [1, 100000] (larger steps or narrower axes)");
  if (g.nominals.empty()) throw std::invalid_argument("grid search needs at least one nominal configuration");
  for (const auto& p : g.nominals) validate(p);
  validate(g.uncertainty);
}

GridCandidate evaluate_triple(const GridSpec& g, double fm, double fl, double fc) {
  GridCandidate c{fm, fl, fc, 0.0, 0.0, std::numeric_limits<double>::infinity(), true};
  const DesignSpec spec = DesignSpec::from_hz(fc, fm, fl, g.fs);
  SylvesterMapper mapper(spec);
  AnalysisOptions opt;
  opt.points = g.points;
  opt.compute_t = false;
  for (const PlantParameters& nominal : g.nominals) {
    ThetaC theta;
    if (mapper.map(nominal, theta) != MapStatus::kOk) {
      c.feasible = false;
      return c;
    }
    const NominalLoop loop(nominal, spec, theta);
    const LoopReport r = analyse(loop, g.uncertainty, opt);
    c.margin = std::max(c.margin, r.robustness.value);
    c.s_peak = std::max(c.s_peak, r.s_peak.value);
    c.s_bandwidth_hz = std::min(c.s_bandwidth_hz, r.s_bandwidth_hz.value_or(0.0));
    if (!r.stable || !r.robustness_satisfied) c.feasible = false;
  }
  return c;
}

GridResult grid_search(const GridSpec& g, const std::function<void(std::size_t, std::size_t)>& progress) {
  validate(g);
  const auto fms = g.fm.values(), fcs = g.fc.values();
  const auto fls = g.tie_fm_fl ? std::vector<double>{0.0} : g.fl.values();
  const std::size_t total = fms.size() * fls.size() * fcs.size();
  GridResult res;
  for (double fm : fms)
    for (double fl_axis : fls) {
      const double fl = g.tie_fm_fl ? fm : fl_axis;
      std::optional<GridCandidate> pair_best;
      for (double fc : fcs) {
        const GridCandidate c = evaluate_triple(g, fm, fl, fc);
        ++res.evaluated;
        if (progress) progress(res.evaluated, total);
        if (!c.feasible) continue;
        ++res.feasible;
        if (!pair_best || c.s_peak < pair_best->s_peak) pair_best = c;
      }
      if (pair_best) res.per_pair.push_back(*pair_best);
    }
  for (const GridCandidate& c : res.per_pair) {
    if (!res.best || c.s_bandwidth_hz > res.best->s_bandwidth_hz + 1e-9 ||
        (std::abs(c.s_bandwidth_hz - res.best->s_bandwidth_hz) <= 1e-9 && c.s_peak < res.best->s_peak))
      res.best = c;
  }
  return res;
}

}  // namespace nanomrac::control
