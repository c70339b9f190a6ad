#include "ident/frf.hpp"

#include <algorithm>
#include <cmath>
#include <stdexcept>
#include <string>

#include <Eigen/Dense>
#include <unsupported/Eigen/FFT>

namespace nanomrac::ident {
namespace {

constexpr double kPi = 3.14159265358979323846;
using C = std::complex<double>;

/// Cross spectra summed over averages, per line.
struct Sums {
  std::vector<C> xy, xu;
  std::vector<double> xx, yy, uu;
  explicit Sums(std::size_t n) : xy(n), xu(n), xx(n), yy(n), uu(n) {}
  void add(std::size_t i, C X, C U, C Y) {
    xy[i] += std::conj(X) * Y;
    xu[i] += std::conj(X) * U;
    xx[i] += std::norm(X);
    yy[i] += std::norm(Y);
    uu[i] += std::norm(U);
  }
};

FrequencyResponse finish(const std::vector<double>& f, const Sums& s, int averages, double u_scale) {
  FrequencyResponse r;
  r.averages = averages;
  for (std::size_t i = 0; i < f.size(); ++i) {
    if (std::abs(s.xu[i]) == 0.0 || s.yy[i] == 0.0) continue;
    r.f_hz.push_back(f[i]);
    r.h.push_back(s.xy[i] / s.xu[i]);
    r.coherence.push_back(std::min(1.0, std::norm(s.xy[i]) / (s.xx[i] * s.yy[i])));
    r.u_rms.push_back(std::sqrt(s.uu[i] / averages) * u_scale);
  }
  return r;
}

/// The bins of an n-point DFT within the band where the excitation's power over the measured
/// record is at least 1e-4 of the band's largest (multisine: its own lines stand out by far).
std::vector<int> lines_of(const std::vector<double>& power, int n, double fs, double f_lo, double f_hi) {
  const int lo = std::max(1, static_cast<int>(std::ceil(f_lo * n / fs)));
  const int hi = std::min((n - 1) / 2, static_cast<int>(std::floor(f_hi * n / fs)));
  double peak = 0.0;
  for (int b = lo; b <= hi; ++b) peak = std::max(peak, power[static_cast<std::size_t>(b)]);
  std::vector<int> bins;
  for (int b = lo; b <= hi; ++b)
    if (peak > 0.0 && power[static_cast<std::size_t>(b)] >= 1e-4 * peak) bins.push_back(b);
  return bins;
}

void check(const Excitation& x, const std::vector<double>& u, const std::vector<double>& y) {
  if (u.size() < x.x.size() || y.size() < x.x.size())
    throw std::invalid_argument("the run has " + std::to_string(std::min(u.size(), y.size())) +
                                " samples; the excitation needs " + std::to_string(x.x.size()));
  for (std::size_t k = 0; k < x.x.size(); ++k)
    if (!std::isfinite(u[k]) || !std::isfinite(y[k]))
      throw std::invalid_argument("sample " + std::to_string(k) + " is not finite (u = " + std::to_string(u[k]) +
                                  ", y = " + std::to_string(y[k]) + ")");
}

FrequencyResponse blocks(const Excitation& x, const std::vector<double>& u, const std::vector<double>& y, bool welch) {
  const int n = x.period;
  const std::size_t step = welch ? static_cast<std::size_t>(n / 2) : static_cast<std::size_t>(n);
  const int count = x.spec.periods;
  std::vector<double> win(static_cast<std::size_t>(n), 1.0);
  if (welch)
    for (int k = 0; k < n; ++k) win[static_cast<std::size_t>(k)] = 0.5 - 0.5 * std::cos(2.0 * kPi * k / n);
  Eigen::FFT<double> fft;
  std::vector<double> bx(static_cast<std::size_t>(n)), bu(bx), by(bx);
  std::vector<C> X, U, Y;
  std::vector<std::vector<C>> xs, us, ys;
  std::vector<double> power(static_cast<std::size_t>(n), 0.0);
  for (int p = 0; p < count; ++p) {
    const std::size_t k0 = x.measured_from + static_cast<std::size_t>(p) * step;
    double mx = 0.0, mu = 0.0, my = 0.0;
    for (int k = 0; k < n; ++k) {
      mx += x.x[k0 + static_cast<std::size_t>(k)];
      mu += u[k0 + static_cast<std::size_t>(k)];
      my += y[k0 + static_cast<std::size_t>(k)];
    }
    mx /= n, mu /= n, my /= n;  // the offset out (DC is no line)
    for (int k = 0; k < n; ++k) {
      const auto i = static_cast<std::size_t>(k);
      bx[i] = (x.x[k0 + i] - mx) * win[i];
      bu[i] = (u[k0 + i] - mu) * win[i];
      by[i] = (y[k0 + i] - my) * win[i];
    }
    fft.fwd(X, bx);
    fft.fwd(U, bu);
    fft.fwd(Y, by);
    for (int b = 0; b < n; ++b) power[static_cast<std::size_t>(b)] += std::norm(X[static_cast<std::size_t>(b)]);
    xs.push_back(X), us.push_back(U), ys.push_back(Y);
  }
  const auto bins = lines_of(power, n, x.spec.fs, x.spec.f_lo_hz, x.spec.f_hi_hz);
  std::vector<double> f;
  for (int b : bins) f.push_back(b * x.spec.fs / n);
  Sums s(bins.size());
  for (int p = 0; p < count; ++p)
    for (std::size_t i = 0; i < bins.size(); ++i) {
      const auto b = static_cast<std::size_t>(bins[i]);
      s.add(i, xs[static_cast<std::size_t>(p)][b], us[static_cast<std::size_t>(p)][b], ys[static_cast<std::size_t>(p)][b]);
    }
  // |U(b)| of a rectangular n-point DFT of a line of amplitude A is A n / 2 (Hann: A n / 4): rms A / sqrt 2.
  double wsum = 0.0;
  for (double w : win) wsum += w;
  return finish(f, s, count, std::sqrt(2.0) / wsum);
}

FrequencyResponse steps(const Excitation& x, const std::vector<double>& u, const std::vector<double>& y) {
  Sums s(x.steps.size());
  std::vector<double> f;
  int averages = 0;
  for (std::size_t i = 0; i < x.steps.size(); ++i) {
    const SineStep& st = x.steps[i];
    f.push_back(st.f_hz);
    const int cycles = x.spec.cycles;
    averages = cycles;
    const double w = 2.0 * kPi * st.f_hz / x.spec.fs;
    const std::uint64_t k0 = st.start + st.settle;
    for (int c = 0; c < cycles; ++c) {
      const std::uint64_t a = k0 + st.samples * static_cast<std::uint64_t>(c) / static_cast<std::uint64_t>(cycles);
      const std::uint64_t b = k0 + st.samples * static_cast<std::uint64_t>(c + 1) / static_cast<std::uint64_t>(cycles);
      // Least squares of v = p cos(w k) + q sin(w k) + m over the cycle: the line p - j q.
      Eigen::Matrix3d A = Eigen::Matrix3d::Zero();
      Eigen::Matrix<double, 3, 3> rhs = Eigen::Matrix<double, 3, 3>::Zero();  // columns x, u, y
      for (std::uint64_t k = a; k < b; ++k) {
        const Eigen::Vector3d phi(std::cos(w * static_cast<double>(k)), std::sin(w * static_cast<double>(k)), 1.0);
        A += phi * phi.transpose();
        rhs.col(0) += phi * x.x[k];
        rhs.col(1) += phi * u[k];
        rhs.col(2) += phi * y[k];
      }
      const Eigen::Matrix3d sol = A.ldlt().solve(rhs);
      const C X(sol(0, 0), -sol(1, 0)), U(sol(0, 1), -sol(1, 1)), Y(sol(0, 2), -sol(1, 2));
      s.add(i, X, U, Y);
    }
  }
  return finish(f, s, averages, 1.0 / std::sqrt(2.0));
}

}  // namespace

FrequencyResponse estimate_response(const Excitation& x, const std::vector<double>& u, const std::vector<double>& y) {
  check(x, u, y);
  switch (x.spec.kind) {
    case ExcitationKind::kNoise: return blocks(x, u, y, true);
    case ExcitationKind::kChirp:
    case ExcitationKind::kPrbs:
    case ExcitationKind::kMultisine: return blocks(x, u, y, false);
    case ExcitationKind::kSine: return steps(x, u, y);
  }
  return {};
}

}  // namespace nanomrac::ident
