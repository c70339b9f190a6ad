#include "scan/analysis.hpp"

#include <algorithm>
#include <cmath>
#include <vector>

namespace nanomrac::scan {

PitchResult grating_pitch(const Image& im, double x0, double w) {
  PitchResult out;
  double weighted = 0.0;
  std::vector<double> x, d, sorted, edges;
  for (int r = 0; r < im.lines; ++r) {
    x.clear();
    d.clear();
    for (int p = 0; p < im.pixels; ++p)
      if (std::isfinite(im.at(r, p))) {
        x.push_back(x0 + (p + 0.5) * w);
        d.push_back(im.at(r, p));
      }
    const std::size_t n = x.size();
    if (n < 8) continue;
    // The row's plane.
    double sx = 0, sy = 0, sxx = 0, sxy = 0;
    for (std::size_t i = 0; i < n; ++i) sx += x[i], sy += d[i], sxx += x[i] * x[i], sxy += x[i] * d[i];
    const double det = n * sxx - sx * sx;
    const double b = det > 0 ? (n * sxy - sx * sy) / det : 0.0, a = (sy - b * sx) / n;
    for (std::size_t i = 0; i < n; ++i) d[i] -= a + b * x[i];
    sorted = d;
    std::sort(sorted.begin(), sorted.end());
    const double lo = sorted[n / 4], hi = sorted[3 * n / 4], mid = 0.5 * (lo + hi), band = 0.25 * (hi - lo);
    if (!(hi > lo)) continue;
    edges.clear();
    bool high = d[0] > mid;
    for (std::size_t i = 1; i < n; ++i) {
      if (!high && d[i] >= mid + band) {
        std::size_t q = i;
        while (q > 0 && d[q - 1] >= mid) --q;  // the latest crossing of the mid-level
        if (q > 0) edges.push_back(x[q - 1] + (mid - d[q - 1]) / (d[q] - d[q - 1]) * (x[q] - x[q - 1]));
        high = true;
      } else if (high && d[i] <= mid - band) {
        high = false;
      }
    }
    if (edges.size() < 3) continue;
    std::vector<double> gaps;
    for (std::size_t j = 1; j < edges.size(); ++j) gaps.push_back(edges[j] - edges[j - 1]);
    std::nth_element(gaps.begin(), gaps.begin() + gaps.size() / 2, gaps.end());
    const double spacing = gaps[gaps.size() / 2];
    // Each edge's period index on the median spacing; a least-squares line through them; then
    // once more without the edges more than an eighth of a period off it (an image's border,
    // where a turnaround distorts it, can show a sliver of a line: an edge of no period).
    std::vector<std::pair<double, double>> pts;  // (index, position)
    for (const double e : edges) pts.emplace_back(std::round((e - edges[0]) / spacing), e);
    double slope = 0.0, icpt = 0.0;
    auto fit = [&] {
      double si = 0, se = 0, sii = 0, sie = 0;
      for (const auto& [i, e] : pts) si += i, se += e, sii += i * i, sie += i * e;
      const double m = static_cast<double>(pts.size()), dd = m * sii - si * si;
      if (!(dd > 0)) return false;
      slope = (m * sie - si * se) / dd;
      icpt = (se - slope * si) / m;
      return true;
    };
    if (!fit()) continue;
    pts.erase(std::remove_if(pts.begin(), pts.end(),
                             [&](const auto& q) { return std::abs(q.second - (icpt + slope * q.first)) > spacing / 8.0; }),
              pts.end());
    if (pts.size() < 3 || !fit()) continue;
    const double m = static_cast<double>(pts.size());
    weighted += m * slope;
    out.edges += static_cast<int>(pts.size());
    ++out.rows;
  }
  out.pitch_um = out.edges ? weighted / out.edges : std::nan("");
  return out;
}

double settle_time_s(const std::vector<double>& x, std::size_t from, double target, double band, double fs) {
  Settling s(from, target, band);
  for (std::size_t k = 0; k < x.size(); ++k) s.add(k, x[k]);
  return s.time_s(fs);
}

}  // namespace nanomrac::scan
