#pragma once
// The model of the measured response (frf.hpp), and its fit.
//
//   H(f) = [ Gm(s) + sum_i k_i w_i^2 / (s^2 + 2 zeta_i w_i s + w_i^2) ] Wa(s) Wr(s) Z(f),  s = j 2 pi f
//   Gm(s) = b0 / (s^2 + a1 s + a0)                        eq. (1), the first vibration mode
//   Wa = Wr = wc^2 / (s^2 + sqrt(2) wc s + wc^2)          eq. (2), the sensor's and the amplifier's filters
//   Z(f) = (1 - e^{-j w h}) / (j w h)                      the DAC's zero-order hold, h = 1/fs (y_{k+1}
//                                                         the first ADC sample to see u_k: the hold's
//                                                         sampled equivalent, half a sample of delay)
// with the higher modes i (the paper's Fig. 3 shows a second and a third) as far as the data
// show them. Units: um, V, s, Hz; k_i in um/V (a mode's static gain).
//
// The fit: weighted least squares on the relative error, r_j = w_j (H_model(f_j) / H_j - 1)
// (real part about the error of ln|H|, imaginary part about the phase's, in rad), with w_j^2 =
// gamma_j^2 / (1 - gamma_j^2) (the inverse of the variance the coherence gives H_j, capped at
// 1e4), by Levenberg-Marquardt in ln b0, ln a1, ln a0 (positive), ln f_i, ln zeta_i, k_i and,
// when asked, ln fc. Started from the data: f0 at the largest |H|, zeta from the half-power
// width, the static gain from the lowest lines. Higher modes are tried one at a time where the
// first fit leaves the largest error above 1.3 f0 (or just above the band when the error rises
// towards its end) and kept when they lower the weighted error by at least 30 %, their
// frequency is known within 20 % and their gain within 50 %, and they are damped (zeta >= 1e-3). The uncertainty: the covariance s^2 (J^T J)^-1 of the
// parameters, s^2 the weighted error per degree of freedom (so it holds the model's mismatch as
// well as the noise), one standard deviation, carried to f0, zeta and b0/a0 to first order.
// Configure time; throws std::invalid_argument (too few lines, a fit that does not converge to a
// stable model).
#include <complex>
#include <optional>
#include <vector>

#include "control/plant_model.hpp"
#include "ident/frf.hpp"

namespace nanomrac::ident {

struct Mode {
  double f_hz = 0.0, zeta = 0.02, gain_um_per_v = 0.0;
};

struct Model {
  control::PlantParameters stage;  // b0, a1, a0 of eq. (1)
  std::vector<Mode> modes;         // the higher vibration modes
  double fc_hz = 1100.0;           // Wa = Wr
  double fs = 40000.0;             // the DAQ's rate (Z)
};

/// H(f) of `m` (um/V).
std::complex<double> model_response(const Model& m, double f_hz);

struct FitOptions {
  double f_lo_hz = 0.0, f_hi_hz = 1e300;  // the lines fitted (within the measured ones)
  double fc_hz = 1100.0;                  // Wa = Wr: known (the configuration's) ...
  bool fit_fc = false;                    // ... or fitted from it
  double fs = 40000.0;
  int max_modes = 2;                      // higher modes tried
};

struct Estimate {
  double value = 0.0, sigma = 0.0;  // one standard deviation
};

struct FitResult {
  Model model;
  Estimate b0, a1, a0;          // eq. (1)
  Estimate f0_hz, zeta, dc_gain;  // sqrt(a0) / 2 pi, a1 / (2 sqrt(a0)), b0 / a0 (um/V)
  std::optional<Estimate> fc_hz;  // when fitted
  struct ModeEstimate {
    Estimate f_hz, zeta, gain_um_per_v;
  };
  std::vector<ModeEstimate> modes;
  int lines = 0, iterations = 0;
  double rms_db = 0.0, rms_deg = 0.0;       // the model against the fitted lines (unweighted)
  double max_db = 0.0, max_deg = 0.0;
};

/// Fits the model to `r` (at least 8 lines in the band).
FitResult fit_response(const FrequencyResponse& r, const FitOptions& o);

}  // namespace nanomrac::ident
