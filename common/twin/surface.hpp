#pragma once
// The sample under the probe, for the twin of a scanning stage: a height z(x, y) (um) at the
// probe's true position, read by a height channel with noise and an ADC, as an SPM's
// topography signal is.
//
//   z(x, y) = offset + tilt_x x + tilt_y y + step * g(x, y)
//
// g is a calibration grating of period `pitch` (um): with `kind` lines, g = 1 on the raised
// part of each period along x (a fraction `duty` of it, lines running along y), else 0; with
// grid, g = 1 where both x and y are on the raised part (square islands, as a TGQ/TGX grid).
// Each edge is a linear ramp over `edge_um` (0: a step), so that a tip of finite size or a
// finite bandwidth has something physical to blur. The grating's origin is at (x0, y0): a
// raised part starts there. Flat: g = 0.
//
// The height channel adds white noise of `noise_nm` rms (seeded: the same seed, the same run)
// and quantises to `adc_bits` over +-adc_range_um. RT contract: read() never allocates or
// throws.
#include <cstdint>
#include <random>
#include <string>

namespace nanomrac::twin {

struct SurfaceParams {
  enum class Kind { kFlat, kLines, kGrid };
  Kind kind = Kind::kLines;
  double pitch_um = 1.0;   // the grating's period
  double step_um = 0.02;   // its step height (20 nm, a TGZ1-like grating)
  double duty = 0.5;       // raised fraction of a period, (0, 1)
  double edge_um = 0.0;    // width of each edge's ramp, [0, duty pitch)
  double x0_um = 0.0, y0_um = 0.0;
  double tilt_x = 0.0, tilt_y = 0.0;  // the sample's plane (um per um)
  double offset_um = 0.0;
  double noise_nm = 0.2;   // the height channel's white noise, rms
  int adc_bits = 16;
  double adc_range_um = 5.0;  // +-
  std::uint64_t seed = 7;
};
/// Throws std::invalid_argument naming the bad value and its range.
void validate(const SurfaceParams& p);
/// flat | lines | grid; throws std::invalid_argument naming the allowed values.
SurfaceParams::Kind parse_surface_kind(const std::string& s);
const char* to_string(SurfaceParams::Kind k) noexcept;

class Surface {
 public:
  explicit Surface(const SurfaceParams& p);
  /// The true height at (x, y), without noise or ADC (um). Pure.
  [[nodiscard]] double height(double x_um, double y_um) const noexcept;
  /// The height channel's sample at the probe's true position: height + noise, through the ADC.
  double read(double x_um, double y_um) noexcept;
  [[nodiscard]] const SurfaceParams& params() const noexcept { return p_; }

 private:
  [[nodiscard]] double profile(double u) const noexcept;  // g along one axis, u from the origin
  SurfaceParams p_;
  std::mt19937_64 rng_;
  std::normal_distribution<double> normal_{0.0, 1.0};
};

}  // namespace nanomrac::twin
