#pragma once
// Template definitions for loop_analysis.hpp.
#include <cmath>

namespace nanomrac::control {

template <typename G>
std::optional<double> first_crossing(G&& g, double level, bool rising, const std::vector<double>& grid) {
  auto above = [&](double f) { return rising ? g(f) >= level : g(f) <= level; };
  if (above(grid.front())) return std::nullopt;
  for (std::size_t i = 1; i < grid.size(); ++i) {
    if (!above(grid[i])) continue;
    double lo = std::log(grid[i - 1]), hi = std::log(grid[i]);
    for (int it = 0; it < 60; ++it) {
      const double mid = 0.5 * (lo + hi);
      (above(std::exp(mid)) ? hi : lo) = mid;
    }
    return std::exp(0.5 * (lo + hi));
  }
  return std::nullopt;
}

template <typename G>
Peak peak_of(G&& g, const std::vector<double>& grid) {
  std::size_t best = 0;
  double vbest = -1.0;
  for (std::size_t i = 0; i < grid.size(); ++i) {
    const double v = g(grid[i]);
    if (v > vbest || std::isnan(v)) {
      vbest = v;
      best = i;
      if (std::isnan(v)) return Peak{v, grid[i]};
    }
  }
  double a = std::log(grid[best == 0 ? 0 : best - 1]);
  double b = std::log(grid[best + 1 < grid.size() ? best + 1 : best]);
  const double r = (std::sqrt(5.0) - 1.0) / 2.0;
  double c = b - r * (b - a), d = a + r * (b - a);
  double gc = g(std::exp(c)), gd = g(std::exp(d));
  for (int it = 0; it < 60 && b - a > 1e-12; ++it) {
    if (gc > gd) {
      b = d; d = c; gd = gc; c = b - r * (b - a); gc = g(std::exp(c));
    } else {
      a = c; c = d; gc = gd; d = a + r * (b - a); gd = g(std::exp(d));
    }
  }
  const double fm = std::exp(0.5 * (a + b));
  const double vm = g(fm);
  return vm > vbest ? Peak{vm, fm} : Peak{vbest, grid[best]};
}

}  // namespace nanomrac::control
