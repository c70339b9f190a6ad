#include "twin/twin.hpp"

#include <cmath>
#include <numbers>
#include <stdexcept>
#include <string>

namespace nanomrac::twin {

namespace {
constexpr double kTwoPi = 2.0 * std::numbers::pi;
// Reference frequency of the stage's velocity state [y, y'/w_ref]: fixed, so that a
// payload change (new a0) keeps position and velocity continuous.
constexpr double kWref = kTwoPi * 700.0;

void finite_positive(const std::string& name, double v) {
  if (!std::isfinite(v) || !(v > 0.0))
    throw std::invalid_argument(name + " = " + std::to_string(v) + " is out of range: it must be finite and > 0");
}

// States: Wr [v, v'/wc] (2), stage [y, y'/wref] (2), mode2 (2), mode3 (2), Wa (2).
// Inputs: u (amplifier output, held), d_h (held), and for a coupled twin the other axes'
// displacement (held) into Wa.
struct Linear {
  Eigen::MatrixXd A, B;
};

Linear build(const TwinParams& p, const control::PlantParameters& st, bool ideal) {
  const double wc = kTwoPi * p.fc_hz;
  Linear L;
  L.A = Eigen::MatrixXd::Zero(10, 10);
  L.B = Eigen::MatrixXd::Zero(10, p.coupled ? 3 : 2);
  // Wr: v'' = wc^2 (u - v) - sqrt2 wc v', states [v, v'/wc]
  L.A(0, 1) = wc;
  L.A(1, 0) = -wc;
  L.A(1, 1) = -std::sqrt(2.0) * wc;
  L.B(1, 0) = wc;
  // stage: y'' = -a0 y - a1 y' + b0 (v + d)
  L.A(2, 3) = kWref;
  L.A(3, 2) = -st.a0 / kWref;
  L.A(3, 3) = -st.a1;
  L.A(3, 0) += st.b0 / kWref;
  L.B(3, 1) += st.b0 / kWref;
  // modes: q'' = -w^2 q - 2 zeta w q' + k w^2 (v + d)
  const VibrationMode modes[2] = {p.mode2, p.mode3};
  for (int m = 0; m < 2; ++m) {
    const int i = 4 + 2 * m;
    const VibrationMode& md = modes[m];
    if (ideal || md.dc_gain_um_per_v == 0.0) {
      L.A(i, i) = -1.0;  // inert, decoupled
      L.A(i + 1, i + 1) = -1.0;
      continue;
    }
    const double w = kTwoPi * md.f_hz;
    L.A(i, i + 1) = w;
    L.A(i + 1, i) = -w;
    L.A(i + 1, i + 1) = -2.0 * md.zeta * w;
    L.A(i + 1, 0) += md.dc_gain_um_per_v * w;
    L.B(i + 1, 1) += md.dc_gain_um_per_v * w;
  }
  // Wa on y_s = y + q2 + q3: s'' = wc^2 (y_s - s) - sqrt2 wc s'
  L.A(8, 9) = wc;
  L.A(9, 8) = -wc;
  L.A(9, 9) = -std::sqrt(2.0) * wc;
  L.A(9, 2) += wc;
  if (p.coupled) L.B(9, 2) = wc;  // the coupled displacement, seen by the sensor with y_s
  if (!ideal) {
    L.A(9, 4) += wc;
    L.A(9, 6) += wc;
  }
  return L;
}
}  // namespace

const char* to_string(TwinParams::Mode m) noexcept { return m == TwinParams::Mode::kIdeal ? "ideal" : "twin"; }

void validate(const TwinParams& p) {
  control::validate(p.before);
  control::validate(p.after);
  finite_positive("fs", p.fs_hz);
  finite_positive("fc", p.fc_hz);
  if (!(p.fc_hz < p.fs_hz / 2.0))
    throw std::invalid_argument("fc = " + std::to_string(p.fc_hz) + " Hz must be below the Nyquist frequency");
  if (p.substeps < 1 || p.substeps > 64) throw std::invalid_argument("twin substeps must be in [1, 64]");
  finite_positive("amplifier gain", p.amp_gain);
  finite_positive("amplifier limit", p.amp_limit_v);
  finite_positive("DAC range", p.dac_range_v);
  finite_positive("ADC range", p.adc_range_v);
  finite_positive("sensor gain", p.sensor_gain_v_per_um);
  if (p.dac_bits < 4 || p.dac_bits > 32 || p.adc_bits < 4 || p.adc_bits > 32)
    throw std::invalid_argument("DAC/ADC bits must be in [4, 32]");
  if (!(p.noise_white_nm >= 0.0) || !(p.noise_coloured_nm >= 0.0) || !std::isfinite(p.noise_white_nm + p.noise_coloured_nm))
    throw std::invalid_argument("sensor noise levels must be finite and >= 0 nm");
  finite_positive("noise corner", p.noise_corner_hz);
  for (const VibrationMode* m : {&p.mode2, &p.mode3}) {
    if (m->dc_gain_um_per_v == 0.0) continue;
    finite_positive("vibration mode frequency", m->f_hz);
    finite_positive("vibration mode damping", m->zeta);
    if (!(m->f_hz < p.fs_hz / 2.0)) throw std::invalid_argument("vibration mode above Nyquist");
  }
  if (std::isnan(p.change_time_s) || p.change_time_s < 0.0)
    throw std::invalid_argument("payload change time must be >= 0 s (inf: none)");
  validate(p.hysteresis);
}

DigitalTwin::DigitalTwin(const TwinParams& p)
    : p_((validate(p), p)),
      h_(1.0 / p.fs_hz),
      ideal_(p.mode == TwinParams::Mode::kIdeal),
      lin_before_([&] {
        const Linear L = build(p, p.before, p.mode == TwinParams::Mode::kIdeal);
        return control::LinearBs3(L.A, L.B, 1.0 / p.fs_hz, control::InputHold::kZero, p.substeps);
      }()),
      lin_after_([&] {
        const Linear L = build(p, p.after, p.mode == TwinParams::Mode::kIdeal);
        return control::LinearBs3(L.A, L.B, 1.0 / p.fs_hz, control::InputHold::kZero, p.substeps);
      }()),
      hyst_(p.hysteresis, 1.0 / p.fs_hz),
      rng_(p.seed) {
  x_ = Eigen::VectorXd::Zero(10);
  c_ys_ = Eigen::RowVectorXd::Zero(10);
  c_ys_[2] = 1.0;
  if (!ideal_) {
    c_ys_[4] = 1.0;
    c_ys_[6] = 1.0;
  }
  c_wa_ = Eigen::RowVectorXd::Zero(10);
  c_wa_[8] = 1.0;
  c_wr_ = Eigen::RowVectorXd::Zero(10);
  c_wr_[0] = 1.0;
  coloured_a_ = std::exp(-kTwoPi * p.noise_corner_hz * h_);
  coloured_gain_ = std::sqrt(1.0 - coloured_a_ * coloured_a_) * p.noise_coloured_nm;  // stationary rms = noise_coloured_nm
  change_k_ = std::isinf(p.change_time_s) ? std::numeric_limits<std::uint64_t>::max()
                                          : static_cast<std::uint64_t>(std::llround(p.change_time_s * p.fs_hz));
}

double DigitalTwin::quantise(double v, double range, int bits) noexcept {
  const double lsb = 2.0 * range / std::ldexp(1.0, bits);
  const double c = std::min(range - lsb, std::max(-range, v));
  return std::round(c / lsb) * lsb;
}

double dac_held(const TwinParams& p, double u) noexcept {
  if (p.mode == TwinParams::Mode::kIdeal) return u;
  return DigitalTwin::quantise(u / p.amp_gain, p.dac_range_v, p.dac_bits) * p.amp_gain;
}

double DigitalTwin::true_position() const noexcept { return c_ys_.dot(x_); }

double DigitalTwin::read_adc() noexcept {
  const double y = c_wa_.dot(x_);
  if (ideal_) return y;
  coloured_ = coloured_a_ * coloured_ + coloured_gain_ * normal_(rng_);
  const double noisy = y + 1e-3 * (p_.noise_white_nm * normal_(rng_) + coloured_);
  return quantise(noisy * p_.sensor_gain_v_per_um, p_.adc_range_v, p_.adc_bits) / p_.sensor_gain_v_per_um;
}

void DigitalTwin::write_dac(double u) noexcept {
  if (k_ == change_k_) payload_ = true;
  double v[3];
  v[2] = coupling_;  // read only by a coupled twin's third input
  dac_value_ = dac_held(p_, u);
  if (ideal_) {
    saturated_ = false;
    u_a_ = c_wr_.dot(x_);
    v[0] = u;
    v[1] = 0.0;
  } else {
    double amp = dac_value_;
    saturated_ = std::abs(u / p_.amp_gain) >= p_.dac_range_v || std::abs(amp) >= p_.amp_limit_v;
    amp = std::min(p_.amp_limit_v, std::max(-p_.amp_limit_v, amp));
    u_a_ = c_wr_.dot(x_);
    v[0] = amp;
    v[1] = hyst_.update(u_a_);
  }
  (payload_ ? lin_after_ : lin_before_).step(x_, v);
  ++k_;
}

}  // namespace nanomrac::twin
