#include "scan/trajectory.hpp"

#include <algorithm>
#include <cmath>
#include <cstring>
#include <sstream>
#include <stdexcept>

namespace nanomrac::scan {

std::uint64_t table_id(const std::vector<double>& points_um) noexcept {
  std::uint64_t h = 14695981039346656037ull;  // FNV-1a 64: offset basis, prime 2^40 + 2^8 + 0xb3
  for (const double v : points_um) {
    unsigned char b[sizeof v];
    std::memcpy(b, &v, sizeof v);
    for (const unsigned char c : b) h = (h ^ c) * 1099511628211ull;
  }
  return h == 0 ? 1 : h;
}

namespace {

std::string num(double x) {
  std::ostringstream o;
  o.precision(6);
  o << x;
  return o.str();
}

void finite(double x, const std::string& what) {
  if (!std::isfinite(x)) throw std::invalid_argument(what + " = " + num(x) + " is not a finite number");
}

void positive(double x, const std::string& what) {
  if (!std::isfinite(x) || !(x > 0.0)) throw std::invalid_argument(what + " = " + num(x) + " must be > 0");
}

void check_limits(const MoveLimits& l, const std::string& what) {
  positive(l.v_um_s, what + ".v_um_s");
  positive(l.a_um_s2, what + ".a_um_s2");
  positive(l.j_um_s3, what + ".j_um_s3");
}

std::string axis_name(int a) { return std::string(1, "xyz"[a]); }

void within(double lo, double hi, const Travel& t, int axis, const std::string& what) {
  if (lo < t.min_um || hi > t.max_um)
    throw std::invalid_argument(what + " spans [" + num(lo) + ", " + num(hi) + "] um, beyond axis " + axis_name(axis) +
                                "'s travel [" + num(t.min_um) + ", " + num(t.max_um) + "] um");
}

}  // namespace

// ---- Move ------------------------------------------------------------------------------

Move::Move(double x0, double x1, const MoveLimits& lim) : x0_(x0), x1_(x1) {
  finite(x0, "move start");
  finite(x1, "move target");
  check_limits(lim, "move limits");
  const double D = std::abs(x1 - x0), s = x1 >= x0 ? 1.0 : -1.0;
  const double V = lim.v_um_s, A = lim.a_um_s2, J = lim.j_um_s3;
  for (auto& p : ph_) p = Phase{0.0, x0, 0.0, 0.0, 0.0};
  if (D == 0.0) return;
  if (V * J >= A * A) {
    tj_ = A / J;
    ta_ = tj_ + V / A;
  } else {
    tj_ = std::sqrt(V / J);
    ta_ = 2.0 * tj_;
  }
  tv_ = D / V - ta_;
  if (tv_ < 0.0) {  // V is not reached
    tv_ = 0.0;
    if (D >= 2.0 * A * A * A / (J * J)) {
      tj_ = A / J;
      ta_ = 0.5 * (tj_ + std::sqrt(tj_ * tj_ + 4.0 * D / A));
    } else {
      tj_ = std::cbrt(D / (2.0 * J));
      ta_ = 2.0 * tj_;
    }
  }
  const double tc = std::max(0.0, ta_ - 2.0 * tj_);
  const std::array<double, 7> dur{tj_, tc, tj_, tv_, tj_, tc, tj_};
  const std::array<double, 7> jerk{J, 0.0, -J, 0.0, -J, 0.0, J};
  double t = 0.0, p = x0, v = 0.0, a = 0.0;
  for (std::size_t i = 0; i < 7; ++i) {
    const double d = dur[i], j = s * jerk[i];
    ph_[i] = Phase{t, p, v, a, j};
    p += v * d + a * d * d / 2.0 + j * d * d * d / 6.0;
    v += a * d + j * d * d / 2.0;
    a += j * d;
    t += d;
  }
  t_end_ = t;
}

const Move::Phase& Move::phase(double t) const noexcept {
  std::size_t i = 6;
  while (i > 0 && ph_[i].t0 > t) --i;
  return ph_[i];
}

double Move::at(double t) const noexcept {
  if (t <= 0.0) return x0_;
  if (t >= t_end_) return x1_;
  const Phase& f = phase(t);
  const double u = t - f.t0;
  return f.p0 + f.v0 * u + f.a0 * u * u / 2.0 + f.j * u * u * u / 6.0;
}

double Move::velocity(double t) const noexcept {
  if (t <= 0.0 || t >= t_end_) return 0.0;
  const Phase& f = phase(t);
  const double u = t - f.t0;
  return f.v0 + f.a0 * u + f.j * u * u / 2.0;
}

double Move::acceleration(double t) const noexcept {
  if (t <= 0.0 || t >= t_end_) return 0.0;
  const Phase& f = phase(t);
  return f.a0 + f.j * (t - f.t0);
}

// ---- names -----------------------------------------------------------------------------

const char* to_string(SlowMode m) noexcept { return m == SlowMode::kRamp ? "ramp" : "staircase"; }

SlowMode parse_slow_mode(const std::string& s) {
  if (s == "staircase") return SlowMode::kStaircase;
  if (s == "ramp") return SlowMode::kRamp;
  throw std::invalid_argument("raster.slow = '" + s + "' is unknown (allowed: staircase, ramp)");
}

// ---- Trajectory --------------------------------------------------------------------------

Trajectory::Trajectory(const TrajectorySpec& s) : s_(s), h_(0.0) {
  positive(s.fs, "fs");
  h_ = 1.0 / s.fs;
  if (s.axes < 1 || s.axes > kMaxAxes)
    throw std::invalid_argument("axes = " + std::to_string(s.axes) + " is out of range [1, " + std::to_string(kMaxAxes) + "]");
  check_limits(s.approach, "approach");
  for (int a = 0; a < s.axes; ++a) {
    const Travel& t = s.travel[a];
    finite(t.min_um, "travel of axis " + axis_name(a) + " (min)");
    finite(t.max_um, "travel of axis " + axis_name(a) + " (max)");
    if (!(t.min_um < t.max_um))
      throw std::invalid_argument("travel of axis " + axis_name(a) + ": [" + num(t.min_um) + ", " + num(t.max_um) + "] is empty");
    finite(s.start_um[a], "start of axis " + axis_name(a));
    within(s.start_um[a], s.start_um[a], t, a, "the start of axis " + axis_name(a));
  }
  std::array<bool, kMaxAxes> rastered{};
  std::uint64_t end = 0;  // samples after the lead-in until every waveform has ended
  bool continuous = false;
  if (s.raster) {
    const RasterSpec& r = *s.raster;
    positive(r.line_rate_hz, "raster.line_rate_hz");
    const double per_line = s.fs / r.line_rate_hz;
    const double rounded = std::round(per_line);
    if (std::abs(per_line - rounded) > 1e-9 * per_line || rounded < 4.0 || std::fmod(rounded, 2.0) != 0.0)
      throw std::invalid_argument("raster.line_rate_hz = " + num(r.line_rate_hz) + " gives " + num(per_line) +
                                  " samples per line at fs = " + num(s.fs) +
                                  " Hz: a line must be an even number (>= 4) of samples (e.g. 50 Hz: " +
                                  num(s.fs / 50.0) + ")");
    line_ = static_cast<std::uint32_t>(rounded);
    positive(r.fast_range_um, "raster.fast_range_um");
    finite(r.fast_centre_um, "raster.fast_centre_um");
    finite(r.slow_range_um, "raster.slow_range_um");
    if (r.slow_range_um < 0.0) throw std::invalid_argument("raster.slow_range_um = " + num(r.slow_range_um) + " must be >= 0");
    finite(r.slow_centre_um, "raster.slow_centre_um");
    if (r.lines < 1 || r.lines > 65536)
      throw std::invalid_argument("raster.lines = " + std::to_string(r.lines) + " is out of range [1, 65536]");
    if (r.pixels < 1 || r.pixels > 65536)
      throw std::invalid_argument("raster.pixels = " + std::to_string(r.pixels) + " is out of range [1, 65536]");
    if (!(r.turnaround >= 0.0 && r.turnaround <= 0.5))
      throw std::invalid_argument("raster.turnaround = " + num(r.turnaround) + " is out of range [0, 0.5]");
    if (r.frames < 0) throw std::invalid_argument("raster.frames = " + std::to_string(r.frames) + " must be >= 0 (0: continuous)");
    if (r.fast_axis < 0 || r.fast_axis >= s.axes || r.slow_axis < 0 || r.slow_axis >= s.axes || r.fast_axis == r.slow_axis)
      throw std::invalid_argument("raster: fast axis " + std::to_string(r.fast_axis) + " and slow axis " +
                                  std::to_string(r.slow_axis) + " must be two different axes of the " +
                                  std::to_string(s.axes) + " (0-based)");
    rastered[r.fast_axis] = rastered[r.slow_axis] = true;
    const double H = (line_ / 2) * h_;
    tau_ = r.turnaround * H;
    v_ = r.fast_range_um / (H - tau_ / 2.0);
    acc_ = tau_ > 0.0 ? 2.0 * v_ / tau_ : 0.0;
    usable_ = (H - tau_) / (H - tau_ / 2.0);
    const double per_pixel = (H - tau_) * s.fs / r.pixels;  // samples per pixel in the linear part
    pixel_sample_.resize(static_cast<std::size_t>(r.pixels));
    pixel_at_.assign(line_ / 2 + 1, -1);
    for (int p = 0; p < r.pixels; ++p) {
      const double tp = tau_ / 2.0 + (p + 0.5) * (H - tau_) / r.pixels;
      const double i = std::floor(tp * s.fs + 0.5);
      if (per_pixel < 1.0 || i < 1.0 || i > line_ / 2 - 1)
        throw std::invalid_argument("raster: " + std::to_string(r.pixels) + " pixels over the " + num((H - tau_) * s.fs) +
                                    " samples of a trace's linear part (line rate " + num(r.line_rate_hz) +
                                    " Hz, turnaround " + num(r.turnaround) +
                                    "): each pixel needs a sample of its own inside the trace (fewer pixels or a lower line rate)");
      pixel_sample_[p] = static_cast<std::uint32_t>(i);
      pixel_at_[pixel_sample_[p]] = p;
    }
    within(r.fast_centre_um - r.fast_range_um / 2.0, r.fast_centre_um + r.fast_range_um / 2.0, s.travel[r.fast_axis],
           r.fast_axis, "the raster's fast axis");
    within(r.slow_centre_um - r.slow_range_um / 2.0, r.slow_centre_um + r.slow_range_um / 2.0, s.travel[r.slow_axis],
           r.slow_axis, "the raster's slow axis");
    if (r.frames == 0)
      continuous = true;
    else
      end = static_cast<std::uint64_t>(r.frames) * static_cast<std::uint64_t>(r.lines) * line_;
  }
  for (int a = 0; a < s.axes; ++a) {
    if (rastered[a]) continue;
    const AxisWave& w = s.waves[a];
    const std::string n = "axis " + axis_name(a);
    switch (w.kind) {
      case WaveKind::kHold:
        finite(w.hold_um, n + " hold_um");
        within(w.hold_um, w.hold_um, s.travel[a], a, n + "'s hold");
        break;
      case WaveKind::kMove: {
        finite(w.hold_um, n + " move target");
        within(w.hold_um, w.hold_um, s.travel[a], a, n + "'s move target");
        check_limits(w.limits, n + " move limits");
        move_[a] = Move(s.start_um[a], w.hold_um, w.limits);
        end = std::max(end, static_cast<std::uint64_t>(std::ceil(move_[a].duration() * s.fs)));
        break;
      }
      case WaveKind::kSine: {
        const SineSpec& q = w.sine;
        finite(q.amplitude_um, n + " sine amplitude_um");
        if (q.amplitude_um < 0.0) throw std::invalid_argument(n + " sine amplitude_um = " + num(q.amplitude_um) + " must be >= 0");
        positive(q.frequency_hz, n + " sine frequency_hz");
        if (q.frequency_hz >= s.fs / 2.0)
          throw std::invalid_argument(n + " sine frequency_hz = " + num(q.frequency_hz) + " is not below fs/2 = " + num(s.fs / 2.0));
        finite(q.phase_rad, n + " sine phase_rad");
        finite(q.offset_um, n + " sine offset_um");
        within(q.offset_um - q.amplitude_um, q.offset_um + q.amplitude_um, s.travel[a], a, n + "'s sine");
        if (q.cycles == 0)
          continuous = true;
        else
          end = std::max(end, static_cast<std::uint64_t>(std::llround(static_cast<double>(q.cycles) * s.fs / q.frequency_hz)));
        break;
      }
      case WaveKind::kTable: {
        const TableSpec& t = w.table;
        if (t.points_um.empty() || t.points_um.size() > kMaxTablePoints)
          throw std::invalid_argument(n + " table: " + std::to_string(t.points_um.size()) + " points, out of range [1, " +
                                      std::to_string(kMaxTablePoints) + "]");
        if (t.divider < 1) throw std::invalid_argument(n + " table divider = 0 must be >= 1 (samples per point)");
        for (std::size_t i = 0; i < t.points_um.size(); ++i) finite(t.points_um[i], n + " table point " + std::to_string(i));
        const auto [lo, hi] = std::minmax_element(t.points_um.begin(), t.points_um.end());
        within(*lo, *hi, s.travel[a], a, n + "'s table");
        if (t.repeats == 0)
          continuous = true;
        else
          end = std::max(end, static_cast<std::uint64_t>(t.points_um.size()) * t.divider * t.repeats);
        break;
      }
    }
  }
  // The common lead-in: each axis from where it is to its first point, all of them done by
  // the same sample, where every waveform starts.
  for (int a = 0; a < s.axes; ++a) {
    approach_[a] = Move(s.start_um[a], first_point(a), s.approach);
    lead_ = std::max(lead_, static_cast<std::uint64_t>(std::ceil(approach_[a].duration() * s.fs)));
  }
  wave_end_ = end;
  length_ = continuous ? 0 : lead_ + end;
}

double Trajectory::first_point(int a) const {
  if (s_.raster && a == s_.raster->fast_axis) return fast_at(0);
  if (s_.raster && a == s_.raster->slow_axis) {
    const RasterSpec& r = *s_.raster;
    return row_y_um(0) - (r.slow == SlowMode::kRamp ? r.slow_range_um / r.lines / 2.0 : 0.0);
  }
  const AxisWave& w = s_.waves[a];
  switch (w.kind) {
    case WaveKind::kHold: return w.hold_um;
    case WaveKind::kMove: return s_.start_um[a];  // the move itself starts from there
    case WaveKind::kSine: return w.sine.offset_um + w.sine.amplitude_um * std::sin(w.sine.phase_rad);
    case WaveKind::kTable: return w.table.points_um.front();
  }
  return 0.0;
}

double Trajectory::fast_at(std::uint32_t i) const noexcept {
  const RasterSpec& r = *s_.raster;
  const std::uint32_t half = line_ / 2;
  if (i > half) i = line_ - i;  // the retrace mirrors the trace
  const double t = i * h_, H = half * h_, R = r.fast_range_um;
  double x;
  if (tau_ > 0.0 && t < tau_ / 2.0)
    x = -R / 2.0 + acc_ * t * t / 2.0;
  else if (tau_ == 0.0 || t <= H - tau_ / 2.0)
    x = -R / 2.0 + v_ * tau_ / 4.0 + v_ * (t - tau_ / 2.0);
  else
    x = R / 2.0 - acc_ * (H - t) * (H - t) / 2.0;
  return r.fast_centre_um + x;
}

double Trajectory::linear_start_um() const noexcept {
  if (!s_.raster) return 0.0;
  return s_.raster->fast_centre_um - s_.raster->fast_range_um / 2.0 + v_ * tau_ / 4.0;
}

double Trajectory::pixel_um() const noexcept {
  if (!s_.raster) return 0.0;
  return v_ * (line_ / 2 * h_ - tau_) / s_.raster->pixels;
}

double Trajectory::pixel_x_um(int p) const noexcept { return linear_start_um() + (p + 0.5) * pixel_um(); }

bool Trajectory::linear(std::uint64_t k) const noexcept {
  if (!s_.raster || k < lead_) return false;
  const std::uint64_t j = k - lead_;
  const std::uint64_t total = static_cast<std::uint64_t>(s_.raster->frames) * static_cast<std::uint64_t>(s_.raster->lines);
  if (total > 0 && j / line_ >= total) return false;
  std::uint32_t i = static_cast<std::uint32_t>(j % line_);
  if (i > line_ / 2) i = line_ - i;
  const double t = i * h_, H = (line_ / 2) * h_;
  return t >= tau_ / 2.0 && t <= H - tau_ / 2.0;
}

double Trajectory::row_y_um(int n) const noexcept {
  if (!s_.raster) return 0.0;
  const RasterSpec& r = *s_.raster;
  return r.slow_centre_um - r.slow_range_um / 2.0 + (n + 0.5) * r.slow_range_um / r.lines;
}

double Trajectory::wave_at(int a, std::uint64_t j) const noexcept {
  const AxisWave& w = s_.waves[a];
  switch (w.kind) {
    case WaveKind::kHold: return w.hold_um;
    case WaveKind::kMove: return move_[a].at(static_cast<double>(j) * h_);
    case WaveKind::kSine: {
      const SineSpec& q = w.sine;
      if (q.cycles > 0) j = std::min<std::uint64_t>(j, static_cast<std::uint64_t>(std::llround(static_cast<double>(q.cycles) * s_.fs / q.frequency_hz)));
      return q.offset_um + q.amplitude_um * std::sin(2.0 * M_PI * q.frequency_hz * (static_cast<double>(j) * h_) + q.phase_rad);
    }
    case WaveKind::kTable: {
      const TableSpec& t = w.table;
      const std::uint64_t n = t.points_um.size(), q = j / t.divider, rem = j % t.divider;
      if (t.repeats > 0 && q >= n * t.repeats) return t.points_um.back();
      const std::uint64_t i = q % n;
      if (!t.interpolate || rem == 0) return t.points_um[i];
      const bool last = t.repeats > 0 && q + 1 == n * t.repeats;  // towards nothing: held
      const double next = last ? t.points_um[i] : t.points_um[(i + 1) % n];
      return t.points_um[i] + (next - t.points_um[i]) * (static_cast<double>(rem) / t.divider);
    }
  }
  return 0.0;
}

Trajectory::RasterAt Trajectory::raster_at(std::uint64_t j) const noexcept {
  const RasterSpec& r = *s_.raster;
  RasterAt o;
  const std::uint64_t lines = static_cast<std::uint64_t>(r.lines);
  const std::uint64_t total = static_cast<std::uint64_t>(r.frames) * lines;  // 0: continuous
  o.n = j / line_;
  o.i = static_cast<std::uint32_t>(j % line_);
  o.ended = total > 0 && o.n >= total;
  double frac = static_cast<double>(o.i) / line_;  // the ramp's progress through the line
  if (o.ended) {  // hold where the last line ended: the left turning point, the last row's end
    o.n = total - 1;
    o.i = 0;
    frac = 1.0;
  }
  o.frame = o.n / lines;
  const std::uint64_t in_frame = o.n % lines;
  const bool up = o.frame % 2 == 0;
  o.row = up ? in_frame : lines - 1 - in_frame;
  o.y = row_y_um(static_cast<int>(o.row));
  if (r.slow == SlowMode::kRamp) o.y += (up ? 1.0 : -1.0) * (r.slow_range_um / r.lines) * (frac - 0.5);
  o.x = fast_at(o.i);
  return o;
}

double Trajectory::reference(std::uint64_t k, int a) const noexcept {
  if (k < lead_) return approach_[a].at(static_cast<double>(k) * h_);
  const std::uint64_t j = k - lead_;
  if (!s_.raster || (a != s_.raster->fast_axis && a != s_.raster->slow_axis)) return wave_at(a, j);
  const RasterAt o = raster_at(j);
  return a == s_.raster->fast_axis ? o.x : o.y;
}

void Trajectory::at(std::uint64_t k, Point& p, Events& e) const noexcept {
  e = Events{};
  if (k < lead_) {
    e.lead_in = true;
    const double t = static_cast<double>(k) * h_;
    for (int a = 0; a < s_.axes; ++a) p.r[a] = approach_[a].at(t);
    return;
  }
  const std::uint64_t j = k - lead_;
  e.done = length_ > 0 && k >= length_;
  for (int a = 0; a < s_.axes; ++a)
    if (!s_.raster || (a != s_.raster->fast_axis && a != s_.raster->slow_axis)) p.r[a] = wave_at(a, j);
  if (!s_.raster) return;
  const RasterAt o = raster_at(j);
  p.r[s_.raster->fast_axis] = o.x;
  p.r[s_.raster->slow_axis] = o.y;
  e.line = static_cast<std::uint32_t>(o.n);
  e.frame = static_cast<std::uint32_t>(o.frame);
  e.row = static_cast<std::uint32_t>(o.row);
  if (o.ended) return;
  e.line_start = o.i == 0;
  e.retrace = o.i >= line_ / 2;
  e.pixel = pixel_at_[e.retrace ? line_ - o.i : o.i];
}

LineEvents Trajectory::line_events(std::uint64_t n) const {
  if (!s_.raster) throw std::invalid_argument("line_events: the trajectory has no raster");
  const std::uint64_t total = static_cast<std::uint64_t>(s_.raster->frames) * static_cast<std::uint64_t>(s_.raster->lines);
  if (total > 0 && n >= total)
    throw std::invalid_argument("line_events: line " + std::to_string(n) + " is after the scan's " + std::to_string(total));
  LineEvents ev;
  ev.first_k = lead_ + n * line_;
  ev.trace_k.assign(static_cast<std::size_t>(s_.raster->pixels), 0);
  ev.retrace_k.assign(static_cast<std::size_t>(s_.raster->pixels), 0);
  Point p;
  Events e;
  for (std::uint64_t k = ev.first_k; k < ev.first_k + line_; ++k) {
    at(k, p, e);
    if (k == ev.first_k) ev.frame = e.frame, ev.row = e.row;
    if (e.pixel >= 0) (e.retrace ? ev.retrace_k : ev.trace_k)[static_cast<std::size_t>(e.pixel)] = k;
  }
  return ev;
}

}  // namespace nanomrac::scan
