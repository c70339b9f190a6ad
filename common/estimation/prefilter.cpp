#include "estimation/prefilter.hpp"

#include <cmath>
#include <stdexcept>

#include "control/butterworth.hpp"

namespace nanomrac::estimation {

namespace {
std::string num(double v) {
  char b[64];
  std::snprintf(b, sizeof b, "%g", v);
  return b;
}
void positive(const char* name, double v, const char* unit) {
  if (!std::isfinite(v) || !(v > 0.0))
    throw std::invalid_argument(std::string(name) + " = " + num(v) + unit + " is out of range: it must be finite and > 0");
}
}  // namespace

void validate(const PrefilterSpec& p, double fs_hz) {
  const double nyq = fs_hz / 2.0;
  auto below_nyq = [&](const char* name, double v) {
    positive(name, v, " Hz");
    if (!(v < nyq))
      throw std::invalid_argument(std::string(name) + " = " + num(v) + " Hz must be below the Nyquist frequency " +
                                  num(nyq) + " Hz");
  };
  auto order = [](const char* name, int n, int min) {
    if (n < min || n > 6)
      throw std::invalid_argument(std::string(name) + " = " + std::to_string(n) + " is out of range: it must be in [" +
                                  std::to_string(min) + ", 6]");
  };
  if (p.kind == PrefilterSpec::Kind::kNone) {
    below_nyq("prefilter low-pass cut-off", p.lowpass_hz);
    order("prefilter low-pass order", p.lowpass_order, 2);
    return;
  }
  below_nyq("w1_lo_hz", p.w1_lo_hz);
  below_nyq("w1_hi_hz", p.w1_hi_hz);
  if (!(p.w1_hi_hz > p.w1_lo_hz))
    throw std::invalid_argument("w1_hi_hz = " + num(p.w1_hi_hz) + " Hz (W1's upper edge) must be above w1_lo_hz = " +
                                num(p.w1_lo_hz) + " Hz");
  order("W1 order", p.w1_order, 2);
  positive("reference fundamental fr", p.fr_hz, " Hz");
  positive("W2 half width", p.w2_half_width_hz, " Hz");
  if (!(p.fr_hz - p.w2_half_width_hz > 0.0))
    throw std::invalid_argument("W2 band [fr - " + num(p.w2_half_width_hz) + ", fr + " + num(p.w2_half_width_hz) +
                                "] Hz with fr = " + num(p.fr_hz) + " Hz reaches 0 Hz: fr must exceed the half width");
  below_nyq("W2 upper edge", p.fr_hz + p.w2_half_width_hz);
  order("W2 order", p.w2_order, 2);
  if (!std::isfinite(p.k2) || p.k2 < 0.0)
    throw std::invalid_argument("k2 = " + num(p.k2) + " is out of range: it must be finite and >= 0");
}

control::TransferFunction prefilter_tf(const PrefilterSpec& p, double omega_n) {
  if (p.kind == PrefilterSpec::Kind::kNone)
    return control::butterworth_lowpass(p.lowpass_order, 2.0 * M_PI * p.lowpass_hz).rescaled(omega_n);
  const control::TransferFunction w1 = control::butterworth_bandpass(p.w1_order, p.w1_lo_hz, p.w1_hi_hz);
  if (p.k2 == 0.0) return w1.rescaled(omega_n);
  const control::TransferFunction w2 =
      control::butterworth_bandpass(p.w2_order, p.fr_hz - p.w2_half_width_hz, p.fr_hz + p.w2_half_width_hz);
  return w1.rescaled(omega_n) + p.k2 * w2.rescaled(omega_n);
}

PrefilterSpec::Kind parse_prefilter_kind(const std::string& name) {
  if (name == "paper") return PrefilterSpec::Kind::kPaper;
  if (name == "none") return PrefilterSpec::Kind::kNone;
  throw std::invalid_argument("prefilter '" + name + "' is unknown (allowed: paper, none)");
}

const char* to_string(PrefilterSpec::Kind k) noexcept { return k == PrefilterSpec::Kind::kPaper ? "paper" : "none"; }

}  // namespace nanomrac::estimation
