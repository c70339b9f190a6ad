#pragma once
// The digital twin of the stage, amplifier, sensor and DAQ (the paper's Fig. 1 plus what
// its model leaves out). Signal path, one DAQ period h = 1/fs at a time:
//
//   u (V, amplifier-output scale: the law's u_dac) -> DAC: u / G_amp, clamped to
//   +-range, 16-bit, zero-order hold -> x G_amp, clamped to the amplifier limits ->
//   Wr -> u_a -> stage: Gm (Table I, switchable at a time: payload change keeping
//   position and velocity) + 2nd and 3rd vibration modes, driven by u_a + d_h
//   (hysteresis and creep, eq. 1) -> y_s (um) [+ the other axes' coupled displacement,
//   `coupled` twins of a stage of several axes: stage.hpp] -> Wa -> + sensor noise (white and
//   coloured) -> ADC: x sensor gain, clamped, 16-bit -> y (um)
//
// The linear part (Wr, stage, modes, Wa; 10 states) is integrated with BS3 over 4
// sub-steps per sample (folded into one matrix by LinearBs3), with u and d_h held over
// the sample; d_h is evaluated from u_a at the start of the sample.
// `ideal` mode: Wr, Gm, Wa only — linear, noise-free, no quantisation or limits — for
// verification against closed forms. Seeded: the same parameters and seed give the same
// run, bit for bit. RT contract: read_adc() and write_dac() never allocate or throw.

#include <cstdint>
#include <limits>
#include <random>

#include <Eigen/Core>

#include "control/linear_bs3.hpp"
#include "control/mrc_design.hpp"
#include "control/plant_model.hpp"
#include "twin/hysteresis.hpp"

namespace nanomrac::twin {

struct VibrationMode {
  double f_hz = 0.0;
  double zeta = 0.02;
  double dc_gain_um_per_v = 0.0;  // k: G(s) = k w^2 / (s^2 + 2 zeta w s + w^2)
};

struct TwinParams {
  enum class Mode { kIdeal, kTwin };
  Mode mode = Mode::kTwin;
  control::PlantParameters before = control::table1::kWithoutPayload;
  control::PlantParameters after = control::table1::kWithPayload;
  double change_time_s = std::numeric_limits<double>::infinity();  // payload added at this time
  double fc_hz = control::table2::kFcHz;  // Wa = Wr (sim::twin_params sets it from the design)
  double fs_hz = control::kFsHz;
  int substeps = 4;
  double amp_gain = 20.0;       // V/V (PDL200-like)
  double amp_limit_v = 200.0;   // +- (V)
  int dac_bits = 16;
  double dac_range_v = 10.0;    // +-
  int adc_bits = 16;
  double adc_range_v = 10.0;    // +-
  double sensor_gain_v_per_um = 1.0;
  HysteresisParams hysteresis;
  VibrationMode mode2{2350.0, 0.02, 0.0015};
  VibrationMode mode3{4100.0, 0.02, 0.0008};
  double noise_white_nm = 1.0;     // rms, per sample
  double noise_coloured_nm = 1.0;  // rms, first-order coloured
  double noise_corner_hz = 20.0;
  std::uint64_t seed = 1;
  // An axis of a stage of several (stage.hpp): the twin takes a displacement input, the other
  // axes' motion coupled into this one (um, held over the sample: set_coupling_um), added to
  // its stage output before the sensor. Off: the twin of one axis, as before (bit for bit).
  bool coupled = false;
};
/// Throws std::invalid_argument naming the bad value.
void validate(const TwinParams& p);
/// What the twin's DAC holds for a written u (V at the amplifier-output scale, as u): u /
/// amp_gain quantised to dac_bits over +-dac_range_v (round to nearest, clamped), times
/// amp_gain — a whole number of DAC codes, exactly (the LSB times amp_gain is a dyadic
/// fraction for the default calibration). `ideal`: u itself (no DAC). The amplifier's own
/// limit comes after it. RT-safe.
double dac_held(const TwinParams& p, double u) noexcept;
/// "twin" | "ideal" (the configuration's twin.mode).
const char* to_string(TwinParams::Mode m) noexcept;

class DigitalTwin {
 public:
  explicit DigitalTwin(const TwinParams& p);

  /// ADC sample at the current time t_k (um). Call once per period, before write_dac.
  double read_adc() noexcept;
  /// Writes the DAC value for [t_k, t_k + h) (u in V at the amplifier-output scale) and
  /// advances the twin to t_{k+1}.
  void write_dac(double u) noexcept;

  [[nodiscard]] double time() const noexcept { return static_cast<double>(k_) * h_; }
  [[nodiscard]] std::uint64_t sample() const noexcept { return k_; }
  /// Stage position y_s without sensor, filter or ADC (um).
  [[nodiscard]] double true_position() const noexcept;
  /// Amplifier output at the start of the last period (V) and whether it saturated.
  [[nodiscard]] double amplifier_voltage() const noexcept { return u_a_; }
  /// What the DAC holds since the last write_dac (dac_held of its u; 0 before the first).
  [[nodiscard]] double dac_value() const noexcept { return dac_value_; }
  [[nodiscard]] bool saturated() const noexcept { return saturated_; }
  [[nodiscard]] bool payload() const noexcept { return payload_; }
  /// The coupled displacement (um) for the next sample (`coupled` twins; ignored otherwise):
  /// what the other axes move this one by, seen by its sensor and at its probe.
  void set_coupling_um(double d) noexcept { coupling_ = d; }
  [[nodiscard]] double coupling_um() const noexcept { return coupling_; }
  /// Switches the stage configuration now (payload-change command), keeping position
  /// and velocity.
  void set_payload(bool on) noexcept { payload_ = on; }
  [[nodiscard]] const control::PlantParameters& stage() const noexcept { return payload_ ? p_.after : p_.before; }
  [[nodiscard]] const TwinParams& params() const noexcept { return p_; }
  [[nodiscard]] const PiezoHysteresis& hysteresis() const noexcept { return hyst_; }

  /// Quantiser of `bits` over +-range (round to nearest, clamped).
  static double quantise(double v, double range, int bits) noexcept;

 private:
  TwinParams p_;
  double h_;
  bool ideal_;
  control::LinearBs3 lin_before_, lin_after_;
  Eigen::RowVectorXd c_ys_, c_wa_, c_wr_;
  Eigen::VectorXd x_;
  PiezoHysteresis hyst_;
  std::mt19937_64 rng_;
  std::normal_distribution<double> normal_{0.0, 1.0};
  double coloured_ = 0.0, coloured_a_ = 0.0, coloured_gain_ = 0.0;
  double u_a_ = 0.0;
  double dac_value_ = 0.0;
  double coupling_ = 0.0;
  bool saturated_ = false;
  bool payload_ = false;
  std::uint64_t k_ = 0;
  std::uint64_t change_k_;
};

}  // namespace nanomrac::twin
