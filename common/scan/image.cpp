#include "scan/image.hpp"

#include <algorithm>
#include <cmath>
#include <stdexcept>

namespace nanomrac::scan {

namespace {

constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();
constexpr double kPeakShare = 0.8;  // mismatch_px: a correlation peak this close to the best is as good

Image empty_image(int pixels, int lines) {
  Image im;
  im.pixels = pixels;
  im.lines = lines;
  im.v.assign(static_cast<std::size_t>(pixels) * lines, kNaN);
  return im;
}

}  // namespace

double mismatch_px(const Image& a, const Image& b) {
  if (a.pixels != b.pixels || a.lines != b.lines || a.pixels < 3) return kNaN;
  const int P = a.pixels, max_lag = std::max(1, P / 4);
  // Each row centred on its mean over the pixels both images have (one mask for both: a pixel
  // one of them lacks would otherwise weigh on one side of the lags only); then for each lag
  // the normalised cross-correlation (Pearson's r) of the overlapping pairs, pooled over rows.
  // Normalised per lag, a shorter overlap or a baseline does not pull the peak towards 0; for
  // b = a the pairs of l and -l are the same, so the peak is at 0 exactly.
  struct Sums {
    double n = 0, x = 0, y = 0, xx = 0, yy = 0, xy = 0;
  };
  std::vector<double> ca(P), cb(P);
  std::vector<char> m(P);
  std::vector<Sums> acc(2 * max_lag + 1);
  for (int r = 0; r < a.lines; ++r) {
    double sa = 0.0, sb = 0.0;
    int n = 0;
    for (int p = 0; p < P; ++p) {
      m[p] = std::isfinite(a.at(r, p)) && std::isfinite(b.at(r, p));
      if (m[p]) sa += a.at(r, p), sb += b.at(r, p), ++n;
    }
    if (n == 0) continue;
    for (int p = 0; p < P; ++p) {
      ca[p] = m[p] ? a.at(r, p) - sa / n : 0.0;
      cb[p] = m[p] ? b.at(r, p) - sb / n : 0.0;
    }
    // Pixel by pixel, each lag's sums in turn: no lag's sum waits on the last addition (the
    // additions into each lag's sums come in the same order as lag by lag: rows, then p).
    for (int p = 0; p < P; ++p) {
      if (!m[p]) continue;
      const double x = ca[p];
      const int lo = std::max(-max_lag, -p), hi = std::min(max_lag, P - 1 - p);
      for (int l = lo; l <= hi; ++l) {
        if (!m[p + l]) continue;
        const double y = cb[p + l];
        Sums& q = acc[l + max_lag];
        q.n += 1, q.x += x, q.y += y, q.xx += x * x, q.yy += y * y, q.xy += x * y;
      }
    }
  }
  std::vector<double> c(acc.size(), 0.0);
  for (std::size_t i = 0; i < acc.size(); ++i) {
    const Sums& q = acc[i];
    const double vx = q.n * q.xx - q.x * q.x, vy = q.n * q.yy - q.y * q.y;
    c[i] = q.n > 2 && vx > 0.0 && vy > 0.0 ? (q.n * q.xy - q.x * q.y) / std::sqrt(vx * vy) : 0.0;
  }
  const auto best = std::max_element(c.begin(), c.end());
  if (!(*best > 0.0)) return kNaN;
  // A periodic sample (a grating) correlates as well one period further: its lag is known
  // only modulo the period. Taken: the local maximum nearest lag 0 among those within
  // kPeakShare of the best (the usual case: trace and retrace less than half a period apart).
  int i = static_cast<int>(best - c.begin());
  for (int q = 0; q < static_cast<int>(c.size()); ++q) {
    const bool local = (q == 0 || c[q] >= c[q - 1]) && (q + 1 == static_cast<int>(c.size()) || c[q] >= c[q + 1]);
    if (local && c[q] >= kPeakShare * *best && std::abs(q - max_lag) < std::abs(i - max_lag)) i = q;
  }
  double frac = 0.0;
  if (i > 0 && i < static_cast<int>(c.size()) - 1) {
    const double d = c[i - 1] - 2.0 * c[i] + c[i + 1];
    if (d < 0.0) frac = 0.5 * (c[i - 1] - c[i + 1]) / d;
  }
  return (i - max_lag) + frac;
}

void validate(const ImagerTiming& t) {
  for (const auto& [name, v] : {std::pair{"command_delay", t.command_delay}, std::pair{"sensor_delay", t.sensor_delay}})
    if (!std::isfinite(v) || std::abs(v) > kMaxDelay)
      throw std::invalid_argument(std::string("scan imager: ") + name + " = " + std::to_string(v) +
                                  " samples, out of range [-" + std::to_string(static_cast<int>(kMaxDelay)) + ", " +
                                  std::to_string(static_cast<int>(kMaxDelay)) + "]");
}

ScanImager::ScanImager(const Trajectory& t, double settle_band_um, const ImagerTiming& timing) : t_(t), timing_(timing) {
  if (!t.spec().raster) throw std::invalid_argument("scan images need a raster trajectory");
  validate(timing);
  if (timing.command_delay != 0.0 || timing.sensor_delay != 0.0) {
    const double behind = -std::min({0.0, timing.command_delay, timing.sensor_delay, timing.command_delay + timing.sensor_delay});
    lag_ = lag_of(timing);
    std::size_t m = 1;
    while (m < lag_ + static_cast<std::size_t>(std::ceil(behind)) + 3) m <<= 1;
    ring_.assign(m, ScanSample{});
    have_.assign(m, 0);
  }
  const RasterSpec& r = *t.spec().raster;
  P_ = r.pixels;
  N_ = r.lines;
  L_ = t.samples_per_line();
  x0_ = t.linear_start_um();
  w_ = t.pixel_um();
  range_ = r.fast_range_um;
  band_ = settle_band_um > 0.0 ? settle_band_um : 0.1 * r.slow_range_um / r.lines;
  h_ = 1.0 / t.spec().fs;
  for (int d = 0; d < 2; ++d)
  {
    for (auto* v : {&sx_[d], &sy_[d]}) v->assign(P_, 0.0);
    for (auto* v : {&bc_[d], &bm_[d]}) v->assign(P_, Bin{});
  }
  for (auto* v : {&done_.trace_cmd, &done_.retrace_cmd, &done_.trace_meas, &done_.retrace_meas, &done_.trace_x, &done_.trace_y,
                  &done_.retrace_x, &done_.retrace_y})
    v->assign(P_, kNaN);
  for (Frame* f : {&frame_open_, &frame_done_}) {
    for (Image* im : {&f->trace_cmd, &f->retrace_cmd, &f->trace_meas, &f->retrace_meas}) *im = empty_image(P_, N_);
    f->lines.reserve(N_);
  }
}

double ScanImager::Bin::value() const noexcept {
  if (n == 0.0) return kNaN;
  if (lo > 0.0 || hi < 0.0) return sz / n;  // the centre outside the samples' span: no extrapolation
  const double det = n * sdd - sd * sd;
  // (The spread of the offsets against their size: one offset, or rounding's, is a mean.)
  if (!(det > 1e-12 * n * n * (sdd / n + 1e-30))) return sz / n;
  return (sz * sdd - sd * szd) / det;
}

int ScanImager::bin(double x) const noexcept {
  // Pixel p covers [x0 + p w, x0 + (p + 1) w); the linear part's two ends (to rounding) are
  // its first and last pixel's; beyond them: off the image.
  const double q = (x - x0_) / w_;
  if (!(q >= -1e-9 && q <= P_ + 1e-9)) return -1;
  return std::clamp(static_cast<int>(std::floor(q)), 0, P_ - 1);
}

void ScanImager::start_line(std::uint64_t n) {
  open_ = true;
  n_ = n;
  frame_ = static_cast<std::uint32_t>(n / N_);
  const std::uint32_t in_frame = static_cast<std::uint32_t>(n % N_);
  row_ = frame_ % 2 == 0 ? in_frame : N_ - 1 - in_frame;
  if (!frame_open_.lines.empty() && frame_open_.m.frame != frame_) finish_frame();  // a gap across frames
  frame_open_.m.frame = frame_;
  step_ = t_.spec().raster->slow == SlowMode::kStaircase && have_last_row_ && row_ != last_row_;
  for (int d = 0; d < 2; ++d) {
    for (auto* v : {&sx_[d], &sy_[d]}) std::fill(v->begin(), v->end(), 0.0);
    for (auto* v : {&bc_[d], &bm_[d]}) std::fill(v->begin(), v->end(), Bin{});
  }
  e2_ = emax_ = 0.0;
  lin_ = 0;
  win_n_ = 0;
  first_k_ = t_.lead_in() + n * L_;
  last_out_k_ = first_k_;
  any_out_ = false;
}

std::uint64_t ScanImager::lag_of(const ImagerTiming& timing) {
  validate(timing);
  if (timing.command_delay == 0.0 && timing.sensor_delay == 0.0) return 0;
  // Ahead of sample j: command_delay, sensor_delay and their sum.
  const double ahead = std::max({0.0, timing.command_delay, timing.sensor_delay, timing.command_delay + timing.sensor_delay});
  return static_cast<std::uint64_t>(std::ceil(ahead)) + 1;
}

double ScanImager::at(double t, double ScanSample::*field) const noexcept {
  const double fl = std::floor(t);
  if (fl < 0.0) return kNaN;
  const auto i = static_cast<std::uint64_t>(fl);
  const double f = t - fl;
  const std::size_t mask = ring_.size() - 1;
  auto get = [&](std::uint64_t k) {
    const std::size_t q = k & mask;
    return have_[q] && ring_[q].k == k ? ring_[q].*field : kNaN;
  };
  const double a = get(i);
  return f == 0.0 ? a : a + f * (get(i + 1) - a);
}

bool ScanImager::add(const ScanSample& s) {
  frame_complete_ = false;
  if (lag_ == 0) return process(s, s.height, s.y_fast, s.y_fast, s.y_slow);
  const std::size_t q = s.k & (ring_.size() - 1);
  ring_[q] = s;
  have_[q] = 1;
  if (s.k < lag_) return false;
  const std::uint64_t j = s.k - lag_;
  const ScanSample& v = ring_[j & (ring_.size() - 1)];
  if (!have_[j & (ring_.size() - 1)] || v.k != j) return false;  // a missing sample
  const double jd = static_cast<double>(j), dc = timing_.command_delay, ds = timing_.sensor_delay;
  return process(v, at(jd + dc, &ScanSample::height), at(jd + ds, &ScanSample::y_fast), at(jd + dc + ds, &ScanSample::y_fast),
                 at(jd + dc + ds, &ScanSample::y_slow));
}

bool ScanImager::process(const ScanSample& s, double h_cmd, double y_meas, double x_probe, double y_probe) {
  if (s.k < t_.lead_in()) return false;
  const std::uint64_t j = s.k - t_.lead_in(), n = j / L_;
  const RasterSpec& r = *t_.spec().raster;
  if (r.frames > 0 && n >= static_cast<std::uint64_t>(r.frames) * N_) return false;  // after the scan
  bool finished = false;
  if (open_ && n != n_) {  // a gap: the open line ends as it is
    finish_line();
    finished = true;
  }
  if (!open_) start_line(n);
  const std::uint64_t i = j % L_;
  const int d = i >= L_ / 2 ? 1 : 0;
  if (t_.linear(s.k)) {
    // (A NaN from a missing sample bins nowhere: bin() refuses it.)
    if (const int pc = bin(s.r_fast); pc >= 0 && std::isfinite(h_cmd) && std::isfinite(x_probe) && std::isfinite(y_probe)) {
      bc_[d][pc].add(s.r_fast - t_.pixel_x_um(pc), h_cmd);
      sx_[d][pc] += x_probe;
      sy_[d][pc] += y_probe;
    }
    if (const int pm = bin(y_meas); pm >= 0) {
      bm_[d][pm].add(y_meas - t_.pixel_x_um(pm), s.height);
    }
    const double e = s.y_fast - s.ym_fast;
    e2_ += e * e;
    emax_ = std::max(emax_, std::abs(e));
    ++lin_;
  }
  if (step_) {
    win_[win_n_ % kSettleWindow] = s.y_slow - s.r_slow;
    ++win_n_;
    double avg = 0.0;
    const int m = std::min(win_n_, kSettleWindow);
    for (int q = 0; q < m; ++q) avg += win_[q];
    avg /= m;
    if (win_n_ < kSettleWindow || std::abs(avg) > band_) {
      last_out_k_ = s.k;
      any_out_ = true;
    }
  }
  last_k_ = s.k;
  if (i == L_ - 1) {
    finish_line();
    return true;
  }
  return finished;
}

void ScanImager::finish_line() {
  LineMetrics& m = done_.m;
  m = LineMetrics{};
  m.line = static_cast<std::uint32_t>(n_);
  m.frame = frame_;
  m.row = row_;
  m.linear_samples = lin_;
  m.rms_err_um = lin_ ? std::sqrt(e2_ / lin_) : kNaN;
  m.max_err_um = lin_ ? emax_ : kNaN;
  m.rms_err_pct = 100.0 * m.rms_err_um / range_;
  m.max_err_pct = 100.0 * m.max_err_um / range_;
  if (step_) {
    m.settled = !(any_out_ && last_out_k_ == last_k_);
    m.settle_s = !m.settled ? kNaN : any_out_ ? static_cast<double>(last_out_k_ + 1 - first_k_) * h_ : 0.0;
  }
  auto mean = [](double s, double c) { return c > 0.0 ? s / c : kNaN; };
  for (int p = 0; p < P_; ++p) {
    done_.trace_cmd[p] = bc_[0][p].value();
    done_.retrace_cmd[p] = bc_[1][p].value();
    done_.trace_meas[p] = bm_[0][p].value();
    done_.retrace_meas[p] = bm_[1][p].value();
    done_.trace_x[p] = mean(sx_[0][p], bc_[0][p].n);
    done_.trace_y[p] = mean(sy_[0][p], bc_[0][p].n);
    done_.retrace_x[p] = mean(sx_[1][p], bc_[1][p].n);
    done_.retrace_y[p] = mean(sy_[1][p], bc_[1][p].n);
    frame_open_.trace_cmd.at(row_, p) = done_.trace_cmd[p];
    frame_open_.retrace_cmd.at(row_, p) = done_.retrace_cmd[p];
    frame_open_.trace_meas.at(row_, p) = done_.trace_meas[p];
    frame_open_.retrace_meas.at(row_, p) = done_.retrace_meas[p];
  }
  frame_open_.lines.push_back(m);
  fe2_ += e2_;
  flin_ += lin_;
  have_last_row_ = true;
  last_row_ = row_;
  open_ = false;
  if (n_ % N_ == static_cast<std::uint64_t>(N_ - 1)) finish_frame();
}

void ScanImager::finish_frame() {
  FrameMetrics& f = frame_open_.m;
  f.rms_err_um = flin_ ? std::sqrt(fe2_ / static_cast<double>(flin_)) : kNaN;
  f.max_err_um = 0.0;
  double settle_sum = 0.0, settle_max = 0.0;
  int settled = 0;
  f.unsettled = 0;
  for (const LineMetrics& m : frame_open_.lines) {
    if (std::isfinite(m.max_err_um)) f.max_err_um = std::max(f.max_err_um, m.max_err_um);
    if (!m.settled) ++f.unsettled;
    if (std::isfinite(m.settle_s)) {
      settle_sum += m.settle_s;
      settle_max = std::max(settle_max, m.settle_s);
      ++settled;
    }
  }
  f.rms_err_pct = 100.0 * f.rms_err_um / range_;
  f.max_err_pct = 100.0 * f.max_err_um / range_;
  f.settle_mean_s = settled ? settle_sum / settled : kNaN;
  f.settle_max_s = settled ? settle_max : kNaN;
  f.mismatch_px = mismatch_px(frame_open_.trace_cmd, frame_open_.retrace_cmd);
  f.mismatch_measured_px = mismatch_px(frame_open_.trace_meas, frame_open_.retrace_meas);
  f.usable_fraction = t_.usable_fraction();
  frame_done_ = frame_open_;
  frame_complete_ = true;
  for (Image* im : {&frame_open_.trace_cmd, &frame_open_.retrace_cmd, &frame_open_.trace_meas, &frame_open_.retrace_meas})
    std::fill(im->v.begin(), im->v.end(), kNaN);
  frame_open_.lines.clear();
  frame_open_.m = FrameMetrics{};
  fe2_ = 0.0;
  flin_ = 0;
}

}  // namespace nanomrac::scan
