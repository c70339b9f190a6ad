#pragma once
// The measured frequency response of the stage, from an excitation (excitation.hpp) and the
// samples a run of it gave: u_k, what the DAC held over [t_k, t_k + h) (V, at the amplifier's
// output scale), and y_k, the ADC sample at t_k (um), read before u_k is written — so the
// response is the sampled one of the stage behind the DAC's zero-order hold (fit.hpp's Z).
//
// The excitation x is the instrument: H(f) = S_xy(f) / S_xu(f), the ratio of the cross spectra
// of y and of u with x. In open loop u = x (to the DAC's quantisation) and this is the usual
// H1 = S_uy / S_uu; in closed loop (x the reference) it is the indirect estimate that the
// feedback does not bias (noise on y is not correlated with x). The coherence
//   gamma^2(f) = |S_xy|^2 / (S_xx S_yy)  in [0, 1]
// is the fraction of y's power that x explains linearly at f (1: noise-free and linear).
//   noise      Welch: Hann-windowed segments of `period` samples, 50 % overlap;
//   periodic   (chirp, prbs, multisine) each measured period's DFT (rectangular: the response
//              is periodic there), the cross spectra summed over periods;
//   sine       each step's measured cycles, a least-squares fit of cos, sin and a constant
//              per cycle, summed over cycles.
// Lines: the DFT bins within [f_lo, f_hi] that the excitation reaches (multisine: its lines;
// the others: bins with at least 1e-4 of the band's largest power); sine: its frequencies.
// Configure time (allocates); throws std::invalid_argument (too few samples, non-finite ones).
#include <complex>
#include <vector>

#include "ident/excitation.hpp"

namespace nanomrac::ident {

struct FrequencyResponse {
  std::vector<double> f_hz;
  std::vector<std::complex<double>> h;  // y / u (um/V)
  std::vector<double> coherence;        // gamma^2
  std::vector<double> u_rms;            // u's amplitude at the line (V rms per line: a level, for reports)
  int averages = 0;                     // segments, periods or cycles averaged
};

/// H, gamma^2 of the run of `x` that gave u and y (each at least x.x.size() samples, k = 0 the
/// excitation's first sample).
FrequencyResponse estimate_response(const Excitation& x, const std::vector<double>& u, const std::vector<double>& y);

}  // namespace nanomrac::ident
