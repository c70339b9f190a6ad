#include "ident/fit.hpp"

#include <algorithm>
#include <cmath>
#include <stdexcept>
#include <string>

#include <Eigen/Dense>

#include "control/mrc_design.hpp"

namespace nanomrac::ident {
namespace {

constexpr double kPi = 3.14159265358979323846;
using C = std::complex<double>;
using control::format_number;

C butterworth2(C s, double wc) { return wc * wc / (s * s + std::sqrt(2.0) * wc * s + wc * wc); }

C daq(double f_hz, double fs) {
  if (f_hz == 0.0) return 1.0;
  const double wh = 2.0 * kPi * f_hz / fs;
  const C jwh(0.0, wh);
  return (1.0 - std::exp(-jwh)) / jwh;
}

C modal(const Model& m, C s) {
  C g = m.stage.b0 / (s * s + m.stage.a1 * s + m.stage.a0);
  for (const Mode& md : m.modes) {
    const double w = 2.0 * kPi * md.f_hz;
    g += md.gain_um_per_v * w * w / (s * s + 2.0 * md.zeta * w * s + w * w);
  }
  return g;
}

/// The parameters as the fit moves them: ln b0, ln a1, ln a0, per mode ln f, ln zeta, k / k_scale,
/// then ln fc when fitted.
struct Layout {
  int modes = 0;
  bool fc = false;
  double k_scale = 1.0;
  [[nodiscard]] int size() const { return 3 + 3 * modes + (fc ? 1 : 0); }
  [[nodiscard]] Model model(const Eigen::VectorXd& q, const FitOptions& o) const {
    Model m;
    m.stage = {std::exp(q[0]), std::exp(q[1]), std::exp(q[2])};
    for (int i = 0; i < modes; ++i)
      m.modes.push_back({std::exp(q[3 + 3 * i]), std::exp(q[4 + 3 * i]), q[5 + 3 * i] * k_scale});
    m.fc_hz = fc ? std::exp(q[3 + 3 * modes]) : o.fc_hz;
    m.fs = o.fs;
    return m;
  }
};

struct Data {
  std::vector<double> f;
  std::vector<C> h;
  std::vector<double> w;
};

Eigen::VectorXd residual(const Data& d, const Layout& l, const Eigen::VectorXd& q, const FitOptions& o) {
  const Model m = l.model(q, o);
  Eigen::VectorXd r(2 * static_cast<Eigen::Index>(d.f.size()));
  for (std::size_t j = 0; j < d.f.size(); ++j) {
    const C e = d.w[j] * (model_response(m, d.f[j]) / d.h[j] - 1.0);
    r[2 * static_cast<Eigen::Index>(j)] = e.real();
    r[2 * static_cast<Eigen::Index>(j) + 1] = e.imag();
  }
  return r;
}

Eigen::MatrixXd jacobian(const Data& d, const Layout& l, const Eigen::VectorXd& q, const FitOptions& o) {
  Eigen::MatrixXd J(2 * static_cast<Eigen::Index>(d.f.size()), q.size());
  for (Eigen::Index i = 0; i < q.size(); ++i) {
    const double step = 1e-6 * std::max(1.0, std::abs(q[i]));
    Eigen::VectorXd a = q, b = q;
    a[i] += step, b[i] -= step;
    J.col(i) = (residual(d, l, a, o) - residual(d, l, b, o)) / (2.0 * step);
  }
  return J;
}

struct Solution {
  Eigen::VectorXd q;
  double cost = 0.0;
  Eigen::MatrixXd cov;
  int iterations = 0;
};

bool stable(const Model& m) {
  if (!(m.stage.b0 > 0 && m.stage.a1 > 0 && m.stage.a0 > 0 && std::isfinite(m.stage.b0) && std::isfinite(m.stage.a1) &&
        std::isfinite(m.stage.a0)))
    return false;
  for (const Mode& md : m.modes)
    if (!(std::isfinite(md.f_hz) && std::isfinite(md.zeta) && std::isfinite(md.gain_um_per_v) && md.zeta < 10.0)) return false;
  return std::isfinite(m.fc_hz) && m.fc_hz > 0.0;
}

/// Levenberg-Marquardt from q.
Solution solve(const Data& d, const Layout& l, Eigen::VectorXd q, const FitOptions& o) {
  Solution s;
  Eigen::VectorXd r = residual(d, l, q, o);
  double cost = r.squaredNorm(), lambda = 1e-3;
  int it = 0;
  for (; it < 300; ++it) {
    const Eigen::MatrixXd J = jacobian(d, l, q, o);
    const Eigen::MatrixXd A = J.transpose() * J;
    const Eigen::VectorXd g = J.transpose() * r;
    bool moved = false;
    Eigen::VectorXd dq;
    while (lambda < 1e12) {
      Eigen::MatrixXd M = A;
      M.diagonal() += lambda * A.diagonal().cwiseMax(1e-12);
      dq = -M.ldlt().solve(g);
      const Eigen::VectorXd qn = q + dq;
      if (dq.allFinite() && stable(l.model(qn, o))) {
        const Eigen::VectorXd rn = residual(d, l, qn, o);
        const double cn = rn.squaredNorm();
        if (std::isfinite(cn) && cn < cost) {
          const double gain = cost - cn;
          q = qn, r = rn;
          lambda = std::max(lambda / 3.0, 1e-12);
          moved = true;
          if (gain < 1e-12 * cost) it = 1000;  // converged
          cost = cn;
          break;
        }
      }
      lambda *= 4.0;
    }
    if (!moved || dq.cwiseAbs().maxCoeff() < 1e-10) break;
  }
  s.q = q;
  s.cost = cost;
  s.iterations = std::min(it, 300);
  const Eigen::MatrixXd J = jacobian(d, l, q, o);
  const Eigen::Index dof = std::max<Eigen::Index>(1, J.rows() - J.cols());
  const Eigen::MatrixXd A = J.transpose() * J;
  s.cov = A.completeOrthogonalDecomposition().pseudoInverse() * (cost / static_cast<double>(dof));
  return s;
}

Estimate of_log(double ln_value, double var) { return {std::exp(ln_value), std::exp(ln_value) * std::sqrt(std::max(0.0, var))}; }

}  // namespace

std::complex<double> model_response(const Model& m, double f_hz) {
  const C s(0.0, 2.0 * kPi * f_hz);
  const C b = butterworth2(s, 2.0 * kPi * m.fc_hz);
  return modal(m, s) * b * b * daq(f_hz, m.fs);
}

FitResult fit_response(const FrequencyResponse& r, const FitOptions& o) {
  if (!(o.fc_hz > 0.0) || !(o.fs > 0.0)) throw std::invalid_argument("fit: fc = " + format_number(o.fc_hz) + " Hz, fs = " + format_number(o.fs) + " Hz: both must be > 0");
  if (o.max_modes < 0 || o.max_modes > 4) throw std::invalid_argument("fit: max_modes = " + std::to_string(o.max_modes) + " is out of range [0, 4]");
  Data d;
  for (std::size_t j = 0; j < r.f_hz.size(); ++j) {
    if (r.f_hz[j] < o.f_lo_hz || r.f_hz[j] > o.f_hi_hz || !(std::abs(r.h[j]) > 0.0) || !std::isfinite(std::abs(r.h[j]))) continue;
    const double g2 = std::clamp(r.coherence[j], 0.0, 1.0);
    const double w2 = g2 >= 1.0 ? 1e4 : std::min(1e4, g2 / (1.0 - g2));
    d.f.push_back(r.f_hz[j]);
    d.h.push_back(r.h[j]);
    d.w.push_back(std::sqrt(w2));
  }
  if (d.f.size() < 8)
    throw std::invalid_argument("fit: " + std::to_string(d.f.size()) + " lines in [" + format_number(o.f_lo_hz) + ", " +
                                format_number(o.f_hi_hz) + "] Hz; at least 8 are needed");
  // The start: the stage's own response (the filters and the DAQ divided out).
  std::vector<double> g(d.f.size());
  const double wc0 = 2.0 * kPi * o.fc_hz;
  for (std::size_t j = 0; j < d.f.size(); ++j) {
    const C b = butterworth2(C(0.0, 2.0 * kPi * d.f[j]), wc0);
    g[j] = std::abs(d.h[j] / (b * b * daq(d.f[j], o.fs)));
  }
  std::size_t top = 0;
  for (std::size_t j = 0; j < g.size(); ++j)
    if (d.w[j] > 0.5 && g[j] > g[top]) top = j;
  const double f0 = d.f[top], peak = g[top];
  auto crossing = [&](int dir) -> std::optional<double> {
    for (long j = static_cast<long>(top); j >= 0 && j < static_cast<long>(g.size()); j += dir)
      if (g[static_cast<std::size_t>(j)] < peak / std::sqrt(2.0)) return d.f[static_cast<std::size_t>(j)];
    return std::nullopt;
  };
  const auto lo = crossing(-1), hi = crossing(+1);
  double zeta = lo && hi ? (*hi - *lo) / (2.0 * f0) : lo ? (f0 - *lo) / f0 : hi ? (*hi - f0) / f0 : 0.05;
  zeta = std::clamp(zeta, 1e-4, 1.0);
  std::vector<double> low;
  for (std::size_t j = 0; j < g.size(); ++j)
    if (d.f[j] < f0 / 4.0) low.push_back(g[j]);
  double dc = peak * 2.0 * zeta;
  if (!low.empty()) {
    std::nth_element(low.begin(), low.begin() + static_cast<long>(low.size() / 2), low.end());
    dc = low[low.size() / 2];
  }
  const double w0 = 2.0 * kPi * f0;
  Layout l;
  l.fc = o.fit_fc;
  l.k_scale = dc;
  Eigen::VectorXd q(l.size());
  q[0] = std::log(dc * w0 * w0), q[1] = std::log(2.0 * zeta * w0), q[2] = std::log(w0 * w0);
  if (l.fc) q[3] = std::log(o.fc_hz);
  Solution s = solve(d, l, q, o);
  // Higher modes, one at a time, where the fit errs most above the first mode (none once the
  // fit is exact to numerical precision: there is nothing left to explain).
  for (int i = 0; i < o.max_modes && s.cost > 1e-16 * static_cast<double>(d.f.size()); ++i) {
    const Model m = l.model(s.q, o);
    const double f_first = std::sqrt(m.stage.a0) / (2.0 * kPi);
    std::size_t worst = d.f.size();
    double err = 0.0;
    for (std::size_t j = 0; j < d.f.size(); ++j) {
      if (d.f[j] < 1.3 * f_first) continue;
      const double e = std::abs(model_response(m, d.f[j]) / d.h[j] - 1.0) * std::min(1.0, d.w[j]);
      if (e > err) err = e, worst = j;
    }
    if (worst == d.f.size()) break;
    const bool edge = worst + 3 >= d.f.size();  // rising to the band's end: a mode just above it
    const double fi = edge ? 1.15 * d.f.back() : d.f[worst];
    const C sj(0.0, 2.0 * kPi * d.f[worst]);
    const C b = butterworth2(sj, 2.0 * kPi * m.fc_hz);
    const C dg = d.h[worst] / (b * b * daq(d.f[worst], o.fs)) - modal(m, sj);
    const double ratio = d.f[worst] / fi;
    const double k = edge ? dg.real() * (1.0 - ratio * ratio) : -2.0 * 0.02 * dg.imag();
    Layout ln = l;
    ln.modes = l.modes + 1;
    Eigen::VectorXd qn(ln.size());
    qn.head(3 + 3 * l.modes) = s.q.head(3 + 3 * l.modes);
    qn[3 + 3 * l.modes] = std::log(fi), qn[4 + 3 * l.modes] = std::log(0.02), qn[5 + 3 * l.modes] = k / ln.k_scale;
    if (l.fc) qn[ln.size() - 1] = s.q[l.size() - 1];
    const Solution sn = solve(d, ln, qn, o);
    const int a = 3 + 3 * l.modes;
    const double sigma_lnf = std::sqrt(std::max(0.0, sn.cov(a, a)));
    const double zeta_i = std::exp(sn.q[a + 1]), k_i = sn.q[a + 2], sigma_k = std::sqrt(std::max(0.0, sn.cov(a + 2, a + 2)));
    // A mode is kept when it explains the data (30 % less error), its frequency is known within
    // 20 % and its gain within 50 %, and it is a mode (damped: zeta >= 1e-3, not a spike fitted
    // on one noisy line).
    if (!(sn.cost < 0.7 * s.cost) || !(sigma_lnf < 0.2) || !(zeta_i >= 1e-3) || !(sigma_k < 0.5 * std::abs(k_i))) break;
    s = sn, l = ln;
  }
  FitResult out;
  out.model = l.model(s.q, o);
  out.lines = static_cast<int>(d.f.size());
  out.iterations = s.iterations;
  const Eigen::MatrixXd& V = s.cov;
  out.b0 = of_log(s.q[0], V(0, 0));
  out.a1 = of_log(s.q[1], V(1, 1));
  out.a0 = of_log(s.q[2], V(2, 2));
  out.f0_hz = of_log(0.5 * s.q[2] - std::log(2.0 * kPi), 0.25 * V(2, 2));
  out.zeta = of_log(s.q[1] - 0.5 * s.q[2] - std::log(2.0), V(1, 1) + 0.25 * V(2, 2) - V(1, 2));
  out.dc_gain = of_log(s.q[0] - s.q[2], V(0, 0) + V(2, 2) - 2.0 * V(0, 2));
  for (int i = 0; i < l.modes; ++i) {
    const int a = 3 + 3 * i;
    out.modes.push_back({of_log(s.q[a], V(a, a)), of_log(s.q[a + 1], V(a + 1, a + 1)),
                         {s.q[a + 2] * l.k_scale, std::sqrt(std::max(0.0, V(a + 2, a + 2))) * std::abs(l.k_scale)}});
  }
  if (l.fc) {
    const int a = l.size() - 1;
    out.fc_hz = of_log(s.q[a], V(a, a));
  }
  double sdb = 0.0, sdeg = 0.0;
  for (std::size_t j = 0; j < d.f.size(); ++j) {
    const C ratio = model_response(out.model, d.f[j]) / d.h[j];
    const double db = 20.0 * std::log10(std::abs(ratio)), deg = std::arg(ratio) * 180.0 / kPi;
    sdb += db * db, sdeg += deg * deg;
    out.max_db = std::max(out.max_db, std::abs(db));
    out.max_deg = std::max(out.max_deg, std::abs(deg));
  }
  out.rms_db = std::sqrt(sdb / static_cast<double>(d.f.size()));
  out.rms_deg = std::sqrt(sdeg / static_cast<double>(d.f.size()));
  return out;
}

}  // namespace nanomrac::ident
