#pragma once
// Images of a raster scan (trajectory.hpp), built line by line from the samples the loop
// measured, and the scan's figures of merit.
//
// Each sample of a line's linear part (Trajectory::linear) goes into two bins:
//  - by the commanded fast position r: pixel p = floor((r - x0) / w), x0 the linear part's
//    start, w the pixel width — the image an open-loop scanner draws, where a tracking lag
//    shows as trace and retrace shifted against each other; the bin also keeps the measured
//    fast and slow positions (where the probe really was for that pixel);
//  - by the measured fast position y: p = floor((y - x0) / w) — the probe's height placed where
//    it was (pixels the probe never reached stay empty: NaN).
// Trace and retrace apart.
//
// Timing (ImagerTiming): the height channel reads the sample where the probe truly is, and
// neither position is that. The true position lags the command r by the closed loop's delay
// (for an MRC that tracks y_m = Wm r: Wm's group delay less the sensor's) and the measured y
// lags the true position by the sensor's (its AA filter Wa). A scan controller delays its
// pixel clock by the first and reads its position sensor ahead by the second, so the imager
// pairs, for sample j:
//   commanded image: r(j) with the height of sample j + command_delay;
//   measured image:  y(j + sensor_delay) with the height of sample j;
//   a commanded pixel's measured x, y: at j + command_delay + sensor_delay;
// (fractional delays by linear interpolation between samples), and works lag() samples behind
// the newest sample so that those are in. On a ramp a linear system's output lags its input
// by exactly its group delay at DC, tau = (d1/d0 - n1/n0) (tf.dc_group_delay()): the delays of
// the design give trace and retrace that coincide when y = y_m on the linear part. Zero
// delays (the default): every sample's own r, y and height, lag() = 0.
//
// A pixel's value is its samples' height at its centre: a
// least-squares line through the heights against the samples' offsets from the centre, read at
// the centre (with a few samples per pixel, a plain mean would move each pixel to where its
// samples happen to fall, by up to half a sample's travel, and differently on trace and
// retrace); the mean when the samples sit at one offset or all on one side of the centre (a
// line through them would be extrapolated: a few samples close together made wild pixels).
//
// Per line, over the linear part of trace and retrace: the fast axis's tracking error
// e = y - y_m (the MRC's, as loop/tracking.hpp) as RMS and max |e|, in um and in % of the fast
// range; the slow axis's settling time after its step (staircase: the time from the line's
// first sample until the slow error y - r, averaged over kSettleWindow samples against the
// sensor's noise, stays within the band — by default 10 % of the row pitch — to the line's
// end; NaN for a line without a step, and counted as unsettled if it never gets there).
// Per frame: the same over its lines (RMS over every linear sample), and the trace/retrace
// mismatch: the lag (in pixels, sub-pixel by a parabola through the peak) that maximises the
// normalised cross-correlation of the commanded-position trace and retrace images (and,
// as mismatch_measured_px, of the measured-position ones)
//   c(l) = Pearson's r of the pairs (T[p], R[p + l]) over all rows,  |l| <= P/4
// each row centred on its mean over the pixels both images have
// (positive: the retrace image lies to the right of the trace image; NaN for a featureless
// frame; for a periodic sample, whose peaks repeat every period, the peak nearest 0 of those
// within 80 % of the best: the mismatch modulo the period, the one below half a period); and the usable fraction of the fast range (the linear part's share, by design).
// Not on the RT path: add() works on the samples the loop hands on (it does not allocate
// after construction, but it is meant for the publisher's or an offline thread).
#include <algorithm>
#include <cstdint>
#include <limits>
#include <vector>

#include "scan/trajectory.hpp"

namespace nanomrac::scan {

constexpr int kSettleWindow = 10;

/// Delays in samples (see above): the true position behind r, and y behind the true position.
struct ImagerTiming {
  double command_delay = 0.0;
  double sensor_delay = 0.0;
};
/// Throws std::invalid_argument naming a delay that is not finite, or beyond +-kMaxDelay.
void validate(const ImagerTiming& t);
constexpr double kMaxDelay = 4096.0;

/// What the loop measured at sample k, for the imager.
struct ScanSample {
  std::uint64_t k = 0;
  double r_fast = 0.0, y_fast = 0.0, ym_fast = 0.0;  // commanded, measured, reference model (um)
  double r_slow = 0.0, y_slow = 0.0;                 // commanded, measured (um)
  double height = 0.0;                               // the height channel (um)
};

/// A pixels x lines image, row-major by row (row 0 at the slow range's low end); NaN: empty.
struct Image {
  int pixels = 0, lines = 0;
  std::vector<double> v;
  [[nodiscard]] double at(int row, int p) const { return v[static_cast<std::size_t>(row) * pixels + p]; }
  double& at(int row, int p) { return v[static_cast<std::size_t>(row) * pixels + p]; }
};

struct LineMetrics {
  std::uint32_t line = 0, frame = 0, row = 0;
  std::uint32_t linear_samples = 0;
  double rms_err_um = 0.0, max_err_um = 0.0, rms_err_pct = 0.0, max_err_pct = 0.0;
  double settle_s = std::numeric_limits<double>::quiet_NaN();  // NaN: no step on this line
  bool settled = true;                                         // false: a step that never settled
};

struct Line {
  LineMetrics m;
  // Per pixel (NaN: no sample): heights binned by commanded and by measured position, and the
  // measured fast and slow positions of the commanded bins.
  std::vector<double> trace_cmd, retrace_cmd, trace_meas, retrace_meas;
  std::vector<double> trace_x, trace_y, retrace_x, retrace_y;
};

struct FrameMetrics {
  std::uint32_t frame = 0;
  double rms_err_um = 0.0, max_err_um = 0.0, rms_err_pct = 0.0, max_err_pct = 0.0;
  double settle_mean_s = std::numeric_limits<double>::quiet_NaN(), settle_max_s = std::numeric_limits<double>::quiet_NaN();
  std::uint32_t unsettled = 0;
  double mismatch_px = std::numeric_limits<double>::quiet_NaN();           // commanded images
  double mismatch_measured_px = std::numeric_limits<double>::quiet_NaN();  // measured images
  double usable_fraction = 0.0;
};

struct Frame {
  FrameMetrics m;
  Image trace_cmd, retrace_cmd, trace_meas, retrace_meas;
  std::vector<LineMetrics> lines;  // in scan order
};

/// The lag of b against a (pixels, sub-pixel) maximising their row-summed cross-correlation
/// (see above); NaN when no lag correlates positively (a featureless image).
double mismatch_px(const Image& a, const Image& b);

class ScanImager {
 public:
  /// `t` must hold a raster (throws std::invalid_argument); settle_band_um <= 0: 10 % of the
  /// row pitch. Keeps a reference to `t`.
  explicit ScanImager(const Trajectory& t, double settle_band_um = 0.0, const ImagerTiming& timing = {});

  /// How many samples the imager works behind the newest one (0 without delays): a line is
  /// complete lag() samples after its last sample, so a scan runs lag() samples past the
  /// trajectory's end (the stage holds there).
  [[nodiscard]] std::uint64_t lag() const noexcept { return lag_; }
  /// lag() of an imager with this timing (throws as validate).
  [[nodiscard]] static std::uint64_t lag_of(const ImagerTiming& timing);

  /// Feeds sample s (in order; a missing sample leaves the pixels that needed it out). Returns true when s completed a line (line() holds it); then
  /// frame_complete() says whether it also completed a frame (frame() holds it). A sample of
  /// a later line while a line is open finishes that one as it is (its missing samples empty).
  bool add(const ScanSample& s);
  [[nodiscard]] const Line& line() const noexcept { return done_; }
  [[nodiscard]] bool frame_complete() const noexcept { return frame_complete_; }
  [[nodiscard]] const Frame& frame() const noexcept { return frame_done_; }

 private:
  [[nodiscard]] int bin(double x) const noexcept;  // pixel of fast position x, or -1
  bool process(const ScanSample& s, double h_cmd, double y_meas, double x_probe, double y_probe);
  // The value of `field` of the kept samples at time t (in samples), interpolated; NaN if a
  // sample it needs is not kept.
  [[nodiscard]] double at(double t, double ScanSample::*field) const noexcept;
  void start_line(std::uint64_t n);
  void finish_line();
  void finish_frame();

  const Trajectory& t_;
  ImagerTiming timing_;
  std::uint64_t lag_ = 0;
  std::vector<ScanSample> ring_;  // the last ring_.size() samples by k % size (a power of two)
  std::vector<char> have_;
  int P_, N_;
  std::uint64_t L_;
  double x0_, w_, range_, band_, h_;
  // The open line: accumulators per pixel (trace 0 / retrace 1; commanded / measured).
  bool open_ = false;
  std::uint64_t n_ = 0;             // its line number
  std::uint32_t frame_ = 0, row_ = 0;
  bool step_ = false;               // it began with a slow step
  // A pixel's samples: a least-squares line through their heights against their offset dx
  // from the pixel's centre, read at dx = 0 (the mean when they all sit at one offset).
  struct Bin {
    double n = 0.0, sd = 0.0, sdd = 0.0, sz = 0.0, szd = 0.0, lo = 0.0, hi = 0.0;
    void add(double dx, double z) noexcept {
      lo = n == 0.0 ? dx : std::min(lo, dx);
      hi = n == 0.0 ? dx : std::max(hi, dx);
      n += 1.0, sd += dx, sdd += dx * dx, sz += z, szd += z * dx;
    }
    [[nodiscard]] double value() const noexcept;
  };
  std::vector<Bin> bc_[2], bm_[2];  // by commanded / measured position; trace 0, retrace 1
  std::vector<double> sx_[2], sy_[2];
  double e2_ = 0.0, emax_ = 0.0;
  std::uint32_t lin_ = 0;
  double win_[kSettleWindow] = {};
  int win_n_ = 0;
  std::uint64_t first_k_ = 0, last_out_k_ = 0, last_k_ = 0;
  bool any_out_ = false, have_last_row_ = false;
  std::uint32_t last_row_ = 0;
  Line done_;
  // The open frame.
  Frame frame_open_, frame_done_;
  bool frame_complete_ = false;
  double fe2_ = 0.0;
  std::uint64_t flin_ = 0;
};

}  // namespace nanomrac::scan
