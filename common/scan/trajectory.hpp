#pragma once
// Trajectories for the RT loop: what every axis is asked to do at sample k, as a pure
// function of k (nothing carried from one sample to the next), so that a scan offline, through
// the services and in replay gives the same reference bit for bit, and any k can be evaluated
// on its own. All axes share one sample clock: the trajectory's waveforms start on the same
// sample on every axis (after a common lead-in that brings each axis from where it is to its
// first point), as a wave generator's synchronised start does.
//
// Waveforms (units: um, s, Hz; fs the loop's sample rate, h = 1/fs):
//
// * Move — a rest-to-rest point-to-point move with a third-order (jerk-limited) profile under
//   bounds V, A, J on |velocity|, |acceleration| and |jerk| (the "S-curve": seven phases of
//   jerk +J, 0, -J, 0, -J, 0, +J). For a distance D (Biagiotti & Melchiorri, Trajectory Planning
//   for Automatic Machines and Robots, Sec. 3.4, with v0 = v1 = 0):
//     A reachable before V (V J >= A^2):  Tj = A/J, Ta = Tj + V/A;  else Tj = sqrt(V/J), Ta = 2 Tj
//     Tv = D/V - Ta (cruise at V);  if Tv < 0 (V not reached), Tv = 0 and
//       D >= 2 A^3/J^2:  Tj = A/J, Ta = (Tj + sqrt(Tj^2 + 4 D/A)) / 2   (from D = A (Ta - Tj) Ta)
//       otherwise:       Tj = (D / 2J)^(1/3), Ta = 2 Tj                 (from D = 2 J Tj^3)
//   and the move takes T = 2 Ta + Tv. Each phase is integrated in closed form.
//
// * Raster — the fast axis a triangle of peak-to-peak range R at the line rate f (one line =
//   trace + retrace, L = fs/f samples, an even integer), with optional rounded turnarounds: a
//   fraction phi of each half-line H = 1/(2f) (tau = phi H, centred on the turning point) at
//   constant acceleration a = 2v/tau, which joins the two linear parts at velocity +-v with
//   v = R / (H - tau/2); within a trace (t in [0, H], from the left turning point):
//     t < tau/2:            x = -R/2 + a t^2 / 2
//     t <= H - tau/2:       x = -R/2 + v tau/4 + v (t - tau/2)          (the linear part)
//     t > H - tau/2:        x =  R/2 - a (H - t)^2 / 2
//   and the retrace mirrors it, x(t) = x(2H - t) (on samples: x(i) = x(L - i)). The linear part
//   spans v (H - tau) = R (H - tau)/(H - tau/2): the usable fraction of the range. Its P pixels
//   have width w = v (H - tau)/P; pixel p's centre is passed at t_p = tau/2 + (p + 1/2)(H - tau)/P
//   (sample round(t_p fs) of the trace, L - round(t_p fs) of the retrace).
//   The slow axis has N lines over its range S, row n at y_n = cy - S/2 + (n + 1/2) S/N: a
//   staircase (y = y_n during line n: the step lands on the line's first sample, where the fast
//   axis is at its left turning point) or a ramp (y rises through the row, y_n -+ S/2N, over the
//   line). Frames alternate up and down (frame 2 scans rows N-1 ... 0), so that no frame ends in
//   a jump of the whole slow range. N frames, or continuous.
//   Events, as a trigger output gives them: each line's first sample, each pixel centre's sample
//   (trace and retrace apart).
//
// * Sine — c + A sin(2 pi f t + phi), for a number of cycles or continuous.
// * Table — an uploaded waveform of up to kMaxTablePoints points per axis, one point every
//   `divider` samples (held, or linearly interpolated towards the next), repeated N times (0:
//   continuous); after the last repeat the last point is held.
// * Hold — a constant.
//
// Configure time allocates and throws std::invalid_argument naming the bad value and its range;
// Trajectory::at() never allocates, locks or throws (RT-safe; tested by malloc interposition).
#include <array>
#include <cstdint>
#include <optional>
#include <string>
#include <vector>

namespace nanomrac::scan {

constexpr int kMaxAxes = 3;
constexpr std::size_t kMaxTablePoints = 262144;

struct MoveLimits {
  double v_um_s = 1000.0;   // |velocity| bound
  double a_um_s2 = 1.0e6;   // |acceleration| bound
  double j_um_s3 = 1.0e9;   // |jerk| bound
};

/// A rest-to-rest jerk-limited move from x0 to x1 (see above). Pure; at() RT-safe.
class Move {
 public:
  Move() = default;
  /// Throws std::invalid_argument on a non-finite position or a bound that is not > 0.
  Move(double x0, double x1, const MoveLimits& lim);
  /// Position at time t (s) from the move's start: x0 before 0, x1 from duration() on.
  [[nodiscard]] double at(double t) const noexcept;
  /// Velocity and acceleration at t (for tests and the settling metrics).
  [[nodiscard]] double velocity(double t) const noexcept;
  [[nodiscard]] double acceleration(double t) const noexcept;
  [[nodiscard]] double duration() const noexcept { return t_end_; }
  /// The phases' times: Tj (jerk), Ta (acceleration phase), Tv (cruise).
  [[nodiscard]] double tj() const noexcept { return tj_; }
  [[nodiscard]] double ta() const noexcept { return ta_; }
  [[nodiscard]] double tv() const noexcept { return tv_; }

 private:
  struct Phase {
    double t0, p0, v0, a0, j;
  };
  [[nodiscard]] const Phase& phase(double t) const noexcept;
  double x0_ = 0.0, x1_ = 0.0, tj_ = 0.0, ta_ = 0.0, tv_ = 0.0, t_end_ = 0.0;
  std::array<Phase, 7> ph_{};
};

enum class SlowMode { kStaircase, kRamp };
const char* to_string(SlowMode m) noexcept;
/// staircase | ramp; throws std::invalid_argument naming the allowed values.
SlowMode parse_slow_mode(const std::string& s);

struct RasterSpec {
  double line_rate_hz = 50.0;  // fast-axis triangle frequency: one trace and one retrace per line
  double fast_range_um = 6.0;  // peak-to-peak excursion of the fast axis (turnarounds included)
  double fast_centre_um = 0.0;
  double slow_range_um = 6.0;  // the image's extent on the slow axis (N rows of S/N)
  double slow_centre_um = 0.0;
  int lines = 256;             // rows per frame
  int pixels = 256;            // pixels per trace (and per retrace) over the linear part
  double turnaround = 0.0;     // phi: fraction of each half-line spent turning, [0, 0.5]
  SlowMode slow = SlowMode::kStaircase;
  int frames = 1;              // 0: continuous
  int fast_axis = 0, slow_axis = 1;
};

struct SineSpec {
  double amplitude_um = 1.0, frequency_hz = 50.0, phase_rad = 0.0, offset_um = 0.0;
  std::uint64_t cycles = 0;  // 0: continuous
};

/// A table's name by its content: FNV-1a 64 of its points' bytes (never 0, which names no table).
std::uint64_t table_id(const std::vector<double>& points_um) noexcept;

struct TableSpec {
  std::vector<double> points_um;  // 1 .. kMaxTablePoints
  std::uint32_t divider = 1;      // samples per point (>= 1)
  std::uint32_t repeats = 1;      // 0: continuous
  bool interpolate = false;       // linear towards the next point (the first after the last)
};

enum class WaveKind { kHold, kMove, kSine, kTable };

/// What one axis outside a raster does.
struct AxisWave {
  WaveKind kind = WaveKind::kHold;
  double hold_um = 0.0;      // kHold: the position (kMove: the move's target)
  MoveLimits limits;         // kMove
  SineSpec sine;             // kSine
  TableSpec table;           // kTable
};

/// An axis's travel: the trajectory must stay within [min_um, max_um].
struct Travel {
  double min_um = -50.0, max_um = 50.0;
};

struct TrajectorySpec {
  double fs = 40000.0;
  int axes = 1;                                 // 1 .. kMaxAxes
  std::array<double, kMaxAxes> start_um{};      // where each axis is at k = 0
  MoveLimits approach;                          // the lead-in move to each axis's first point
  std::optional<RasterSpec> raster;             // a raster on two of the axes, or none
  std::array<AxisWave, kMaxAxes> waves{};       // the axes the raster does not drive
  std::array<Travel, kMaxAxes> travel{};
};

/// The events of one sample (a trigger output's lines).
struct Events {
  bool line_start = false;    // the first sample of a line (raster)
  bool retrace = false;       // the sample is in the line's retrace half
  std::int32_t pixel = -1;    // the pixel whose centre this sample is, or -1
  std::uint32_t line = 0;     // lines begun since the start (raster; 0-based, the current one)
  std::uint32_t frame = 0;    // the current frame
  std::uint32_t row = 0;      // its row (0 .. lines-1)
  bool lead_in = false;       // still in the common lead-in
  bool done = false;          // every waveform has ended (each axis holds its last point)
};

struct Point {
  std::array<double, kMaxAxes> r{};  // reference of each axis (um)
};

/// A raster line's events (a trigger output's, Trajectory::at's for each of its samples): its
/// first sample and each pixel centre's sample, trace and retrace apart (pixel order).
struct LineEvents {
  std::uint64_t first_k = 0;
  std::uint32_t frame = 0, row = 0;
  std::vector<std::uint64_t> trace_k, retrace_k;
};

class Trajectory {
 public:
  /// Checks and prepares `s` (allocates; throws std::invalid_argument naming the bad value).
  explicit Trajectory(const TrajectorySpec& s);

  /// The reference and events of sample k. RT-safe: no allocation, lock or throw.
  void at(std::uint64_t k, Point& p, Events& e) const noexcept;

  /// Line n's events (a raster's; allocates: not for the RT thread). Throws
  /// std::invalid_argument without a raster or for a line after the scan.
  [[nodiscard]] LineEvents line_events(std::uint64_t n) const;
  /// Axis a's reference at sample k: at()'s value, computed for that axis alone. RT-safe.
  [[nodiscard]] double reference(std::uint64_t k, int a) const noexcept;
  /// Samples of the common lead-in: every waveform starts at this sample.
  [[nodiscard]] std::uint64_t lead_in() const noexcept { return lead_; }
  /// Samples until every waveform has ended (lead-in included); 0 for a continuous one.
  [[nodiscard]] std::uint64_t length() const noexcept { return length_; }
  /// Raster: samples per line, the linear part's velocity (um/s) and the usable fraction of
  /// the fast range; the trace sample of each pixel centre (ascending).
  [[nodiscard]] std::uint32_t samples_per_line() const noexcept { return line_; }
  [[nodiscard]] double fast_velocity_um_s() const noexcept { return v_; }
  [[nodiscard]] double usable_fraction() const noexcept { return usable_; }
  [[nodiscard]] const std::vector<std::uint32_t>& pixel_samples() const noexcept { return pixel_sample_; }
  /// Raster: whether sample k lies in the linear part of a line of the scan (not the lead-in,
  /// not a turnaround, not after the last frame).
  [[nodiscard]] bool linear(std::uint64_t k) const noexcept;
  /// Raster: the linear part's extent on the fast axis (its start, the left edge of pixel 0)
  /// and a pixel's width (um).
  [[nodiscard]] double linear_start_um() const noexcept;
  [[nodiscard]] double pixel_um() const noexcept;
  /// Raster: the commanded fast position of pixel p's centre and the slow position of row n.
  [[nodiscard]] double pixel_x_um(int p) const noexcept;
  [[nodiscard]] double row_y_um(int n) const noexcept;
  [[nodiscard]] const TrajectorySpec& spec() const noexcept { return s_; }

 private:
  [[nodiscard]] double fast_at(std::uint32_t i) const noexcept;  // within a line, i in [0, L)
  struct RasterAt {  // the raster at sample j after the lead-in
    std::uint64_t n = 0, frame = 0, row = 0;
    std::uint32_t i = 0;
    bool ended = false;
    double x = 0.0, y = 0.0;
  };
  [[nodiscard]] RasterAt raster_at(std::uint64_t j) const noexcept;
  [[nodiscard]] double wave_at(int axis, std::uint64_t j) const noexcept;  // j: samples since lead_in
  [[nodiscard]] double first_point(int axis) const;

  TrajectorySpec s_;
  double h_;
  std::uint64_t lead_ = 0, length_ = 0, wave_end_ = 0;
  std::array<Move, kMaxAxes> approach_{};
  std::array<Move, kMaxAxes> move_{};   // kMove waves
  // Raster
  std::uint32_t line_ = 0;
  double v_ = 0.0, acc_ = 0.0, tau_ = 0.0, usable_ = 0.0;
  std::vector<std::uint32_t> pixel_sample_;  // trace sample of pixel p
  std::vector<std::int32_t> pixel_at_;       // trace half [0, L/2]: pixel p at that sample, or -1
};

}  // namespace nanomrac::scan
