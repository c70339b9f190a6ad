#pragma once
// Identification runs on the in-process twin (issue 24): a run whose reference is an excitation
// (ident/excitation.hpp; RunSpec::identification()), run by the loop's own core one 40 kHz
// sample at a time (loop/closed_loop.hpp),
//   open loop    y_k = ADC;  u_k = x_k -> DAC;  guard                 (the DAC driven directly)
//   closed loop  y_k = ADC;  u_k = MRC law(r_k = x_k, y_k) -> DAC;  guard   (theta_c fixed at the
//                run's initial estimate)
// The safety guard (loop/guard.hpp) applies to both: its position and saturation bounds in open
// loop (there is no y_m to track), all three in closed loop; a trip ends the run (the DAC then
// holds 0, as the loop's safe output) and the result says what and when.
// Then the measured response (ident/frf.hpp) and its fit (ident/fit.hpp), and Fig. 4's sweep:
// the gain at a low frequency (the paper: 10 Hz) against the excitation's amplitude.
// Pure (no I/O).
#include <cstdint>
#include <functional>
#include <string>
#include <vector>

#include "ident/excitation.hpp"
#include "ident/fit.hpp"
#include "ident/frf.hpp"
#include "sim/experiment.hpp"

namespace nanomrac::sim {

struct IdentConfig {
  SimConfig sim;                   // the twin, the design, the guard (and, in closed loop, the run's initial estimate)
  ident::ExcitationSpec excitation;  // V of the DAC in open loop, um of the reference in closed loop
  bool closed_loop = false;
  bool payload = false;            // the twin's stage with the payload (Table I case 1) or without (case 2)
  ident::FitOptions fit;           // fc and fs from the design when left at 0
};

struct IdentResult {
  ident::Excitation excitation;
  std::vector<double> u, y;        // per sample: what the DAC was given (V), the ADC (um)
  control::PlantParameters truth;  // the twin's stage (Table I)
  ident::FrequencyResponse response;
  ident::FitResult fit;
};

/// The run of an identification: the configuration's run with reference excitation, `excitation`,
/// open or closed loop, the payload on or off for all of it, and no adaptation (theta_c fixed at
/// the initial estimate). What the gateway starts through the services too.
loop::RunSpec identification_run(const IdentConfig& c);

/// Runs identification_run(c) with sim::run — the loop service's own driver, so that the same
/// run through the services gives the same samples — and measures and fits its response.
/// Throws std::invalid_argument naming the bad value (the excitation's, the twin's) or
/// std::runtime_error (the guard tripped: what and when; the ADC clipped; a fit that failed).
IdentResult identify(const IdentConfig& c, const std::function<void(double)>& progress = {});

/// The twin's linear response from the DAC's u to the ADC's y at f (um/V), the DAC's hold
/// included (ident::model_response of its stage, its higher modes and its
/// filters; its creep, a linear part of the hysteresis, too): what a measurement at an
/// amplitude below the first play operator's threshold should give.
std::complex<double> twin_linear_response(const twin::TwinParams& t, bool payload, double f_hz);

/// Fig. 4's excitation at one amplitude: `base` (its offset, its seed) as a stepped sine of the
/// one frequency f_hz, `cycles` measured after settle_s, at amplitude_v (V of the DAC).
ident::ExcitationSpec sweep_excitation(const ident::ExcitationSpec& base, double amplitude_v, double f_hz, int cycles,
                                       double settle_s);

struct GainPoint {
  double amplitude_v = 0.0;  // of u (the amplifier's output)
  double gain_um_per_v = 0.0;  // |Y/U| at the frequency
  double relative_change = 0.0;  // against the sweep's first (smallest) amplitude
  double coherence = 0.0;
};

/// Fig. 4: an open-loop sine of f_hz at each amplitude (V of u, ascending), `cycles` measured
/// after settle_s. Throws as identify().
std::vector<GainPoint> gain_sweep(const IdentConfig& c, const std::vector<double>& amplitudes_v, double f_hz = 10.0,
                                  int cycles = 10, double settle_s = 1.0);

}  // namespace nanomrac::sim
