#pragma once
// Butterworth designs (analog).
//
// - butterworth_poles(n, w): the n left-half-plane roots of radius w at angles
//   pi/2 + (2k+1) pi / (2n), k = 0..n-1.
// - butterworth_polynomial(n, w): the monic polynomial with those roots. Used for
//   Lambda(s) (degree 6, radius omega_l) and R_m(s) (degree 7, radius omega_m).
// - butterworth_lowpass(n, wc) = wc^n / B_n(s): unity DC gain, |H(j wc)| = 1/sqrt(2).
// - butterworth_bandpass(n, f_lo, f_hi): low-pass prototype of order n mapped by
//   s -> (s^2 + w0^2) / (s (w_hi - w_lo)), w0 = sqrt(w_lo w_hi): order 2n, relative
//   degree n, |H(j w0)| = 1, |H| = 1/sqrt(2) at f_lo and f_hi.
// Frequencies in rad/s unless the name says _hz. Configure time; throws on bad input.

#include <vector>

#include "control/polynomial.hpp"
#include "control/transfer_function.hpp"

namespace nanomrac::control {

std::vector<Complex> butterworth_poles(int n, double radius);
Polynomial butterworth_polynomial(int n, double radius);
TransferFunction butterworth_lowpass(int n, double omega_c);
TransferFunction butterworth_bandpass(int n, double f_lo_hz, double f_hi_hz);

}  // namespace nanomrac::control
