#pragma once
// The adaptive law's pre-filter of the paper's eq. (11), Section IV-B:
//   Wp(s) = W1(s) + k2 W2(s)
// W1: Butterworth band-pass [475, 900] Hz around the resonance; W2: Butterworth band-pass
// [fr - 10, fr + 10] Hz around the reference's fundamental fr; k2 = 0.01. Band-pass
// order n means a low-pass prototype of order n (filter order 2n, relative degree n);
// the default n = 2 gives Wp relative degree 2, so s^2 Wp is proper as Fig. 8 needs.
// `none` replaces Wp by a Butterworth low-pass (order 2 at 2 kHz by default) that keeps
// the regressor filters proper. Configure time; throws std::invalid_argument naming the
// bad value.

#include <string>

#include "control/transfer_function.hpp"

namespace nanomrac::estimation {

struct PrefilterSpec {
  enum class Kind { kPaper, kNone };
  Kind kind = Kind::kPaper;
  double w1_lo_hz = 475.0;
  double w1_hi_hz = 900.0;
  int w1_order = 2;
  double fr_hz = 50.0;        // reference fundamental
  double w2_half_width_hz = 10.0;
  int w2_order = 2;
  double k2 = 0.01;
  double lowpass_hz = 2000.0;  // kind == kNone
  int lowpass_order = 2;
};

void validate(const PrefilterSpec& p, double fs_hz);
/// Wp(s) as a transfer function (scaled at omega_n, rad/s).
control::TransferFunction prefilter_tf(const PrefilterSpec& p, double omega_n);
PrefilterSpec::Kind parse_prefilter_kind(const std::string& name);  // "paper" | "none"
const char* to_string(PrefilterSpec::Kind k) noexcept;

}  // namespace nanomrac::estimation
