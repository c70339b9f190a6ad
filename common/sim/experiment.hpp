#pragma once
// The paper's experiments (Section V-B) run offline: MRC law + estimator + digital twin,
// one 40 kHz sample at a time, in the order a DAQ loop runs them:
//   y_k = ADC;  u_k = law.step(r_k, y_k) -> DAC;  estimator.step(u_{k-1}, y_k);
//   a newly accepted theta_c is swapped into the law at the sample boundary.
// Presets: payload-step (Fig. 10: no payload, 50 Hz triangle of 3 um, payload added at
// 5 s, 10 s), stationary-1/2/3 (Table III: no payload 3 um; payload 3 um; payload 6 um).
// Pure: no I/O; wall time is measured by the caller-supplied clock (none here).

#include <cstdint>
#include <functional>
#include <limits>
#include <optional>
#include <string>
#include <vector>

#include "control/plant_model.hpp"
#include "estimation/estimator.hpp"
#include "twin/twin.hpp"

namespace nanomrac::sim {

struct ExperimentSpec {
  std::string name = "payload-step";
  bool payload_at_start = false;
  double amplitude_um = 3.0;
  double fr_hz = 50.0;
  double duration_s = 10.0;
  double change_time_s = 5.0;  // inf: no change
};
/// payload-step | stationary-1 | stationary-2 | stationary-3; throws std::invalid_argument.
ExperimentSpec preset(const std::string& name);

/// 50 Hz-style triangle wave of amplitude a (um), zero mean, starting at 0 rising.
double triangle(double t, double amplitude, double f) noexcept;

struct SimConfig {
  ExperimentSpec experiment;
  twin::TwinParams twin;  // mode, noise, hysteresis...; before/after/change set from the experiment
  estimation::EstimatorConfig estimator;
  double initial_estimate_scale = 1.0;  // theta_hat(0) = scale x the true no-payload values (Table I case 2)
  std::optional<control::PlantParameters> initial_estimate;  // overrides the scale when set
  bool anti_windup = false;             // DAC limits +-(dac range x amp gain) with conditional integration
  int record_every = 1;                 // keep every n-th sample in the trace
  int theta_delay = 1;                  // D: a theta_c mapped at sample k applies from k + D (the services' valid_from)
  int harmonics = 0;                    // adaptive harmonic feedforward (0: off, the paper's scheme)
  double harmonic_rate = 20.0;          // its adaptation rate mu (1/s)
  int harmonic_first = 1;               // lowest odd harmonic corrected (3 leaves the fundamental to the MRC)
};
/// Throws std::invalid_argument naming the bad value.
void validate(const SimConfig& c);

struct Trace {
  std::vector<double> t, r, ym, yp, y, u, b0, a1, a0;
};

struct Tracking {
  double rmse_um = 0.0, rmse_rel = 0.0, max_err_um = 0.0, max_err_rel = 0.0;
};

struct ParamTimes {
  std::optional<double> b0, a1, a0;
};

struct SimResult {
  control::PlantParameters truth_before, truth_after;
  bool has_change = false;
  double amplitude_before_v = 0.0, amplitude_after_v = 0.0;  // piezo voltage amplitude used for the truth
  control::PlantParameters final_estimate, mean_last_second;
  ParamTimes convergence, convergence_after_change;
  Tracking tracking;  // last second, e = y_p - y_m (y_p: the measured position)
  std::uint64_t samples = 0, theta_c_updates = 0, refusals = 0, saturated_samples = 0;
  std::string last_refusal;
  bool diverged = false;
  std::string diverged_what;
  double diverged_at_s = 0.0;
  Trace trace;
};

/// The twin parameters an experiment runs with (stage before/after, change time, fs, fc
/// from the config); shared with mrac-plant so that both build the same twin.
twin::TwinParams twin_params(const SimConfig& c);
/// theta_hat(0) of an experiment.
control::PlantParameters initial_estimate(const SimConfig& c);

/// Runs the experiment. progress(fraction) is called about 100 times when set.
SimResult run(const SimConfig& c, const std::function<void(double)>& progress = {});

/// The twin's effective stage parameters seen at a given piezo-voltage amplitude: b0
/// scaled by the hysteresis describing gain G(A) (ideal: Table I unchanged).
control::PlantParameters effective_parameters(const twin::TwinParams& t, const control::PlantParameters& stage,
                                              double amplitude_v);

}  // namespace nanomrac::sim
