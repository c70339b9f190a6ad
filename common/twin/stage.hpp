#pragma once
// The twin of a stage of 1-3 axes (issue 22): a DigitalTwin per axis (twin.hpp: each with its
// own Table I parameters, amplifier, sensor, DAQ channels and hysteresis), the cross-coupling
// between them, and the sample under the probe (surface.hpp).
//
// Cross-coupling, as in a serial-kinematic stage: axis a's motion moves the probe along axis
// b by c[b][a] um per um (the parasitic motion of the fast axis's flexures on the slow axis,
// and back). It is real motion: axis b's sensor sees it (the coupled displacement enters b's
// twin before its sensor filter Wa) and the probe is there:
//     probe_b = y_s,b + sum_{a != b} c[b][a] y_s,a
// with y_s the stage's own output. The coupled displacement is taken at the start of each
// sample and held over it (one sample, 25 us, behind the motion that causes it).
//
// One instant for all channels, as a converter card: read_adc() samples every axis's ADC (and
// takes the coupled motion for the sample), write_axis()/write_dac() write the DACs and advance
// the axes by one sample. The height channel
// reads the surface at the probe's true (x, y).
//
// two_axis_stage(): the documented default (docs/scanning.md): x the paper's stage (Table I),
// y a slower one (half the resonance frequency, the same DC gain and damping ratio: b0/4,
// a1/2, a0/4), coupling 1 % x -> y and 0.5 % y -> x, and a 1 um grating of 20 nm steps on a
// slightly tilted sample; a third axis z, when a stage of 3 axes is asked for (axes = 3: the
// configuration's stage.axes), the paper's plant (Table I) with its own noise (seed 3) and no
// coupling until one is given. RT contract: read_adc(), write_dac() and read_height() never
// allocate or throw.
#include <array>
#include <memory>
#include <optional>

#include "twin/surface.hpp"
#include "twin/twin.hpp"

namespace nanomrac::twin {

constexpr int kMaxStageAxes = 3;

struct StageParams {
  int axes = 2;
  std::array<TwinParams, kMaxStageAxes> axis{};
  std::array<std::array<double, kMaxStageAxes>, kMaxStageAxes> coupling{};  // [to][from], um per um
  std::optional<SurfaceParams> surface;  // under the probe, read at (x, y) = (axis x_axis, axis y_axis)
  int x_axis = 0, y_axis = 1;
};
/// Throws std::invalid_argument naming the bad value (and each axis's as twin::validate).
void validate(const StageParams& p);
/// The two-axis stage described above.
StageParams two_axis_stage();

class StageTwin {
 public:
  explicit StageTwin(const StageParams& p);

  [[nodiscard]] int axes() const noexcept { return p_.axes; }
  /// The sample instant: every axis's coupled displacement for [t_k, t_k + h) taken from the
  /// axes' positions now, and every axis's ADC (um), y[0 .. axes).
  void read_adc(double* y) noexcept;
  /// Axis a's DAC for [t_k, t_k + h): advances that axis by one sample (after read_adc; the
  /// axes in any order, each once per sample).
  void write_axis(int a, double u) noexcept { twin_[a]->write_dac(u); }
  /// Every axis's DAC (u[0 .. axes)): write_axis for each.
  void write_dac(const double* u) noexcept;
  /// The probe's true position along axis a (the stage's own output and the coupled motion).
  [[nodiscard]] double probe_position(int a) const noexcept;
  /// The height channel at the probe's true position (0 without a surface).
  double read_height() noexcept;
  [[nodiscard]] DigitalTwin& axis(int a) noexcept { return *twin_[a]; }
  [[nodiscard]] const DigitalTwin& axis(int a) const noexcept { return *twin_[a]; }
  [[nodiscard]] const StageParams& params() const noexcept { return p_; }

 private:
  StageParams p_;
  std::array<std::unique_ptr<DigitalTwin>, kMaxStageAxes> twin_;
  std::optional<Surface> surface_;
};

}  // namespace nanomrac::twin
