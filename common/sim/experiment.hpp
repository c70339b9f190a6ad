#pragma once
// The paper's experiments (Section V-B) run offline with the services' own driver: the
// loop's run core (loop/run_core.hpp, what mrac-loop's RT thread runs) over the
// in-process twin DAQ, the estimator service's RunEstimator, and the loop's ThetaGate
// between them, one 40 kHz sample at a time, in the order a DAQ loop runs them:
//   y_k = ADC;  u_k = ClosedLoop::tick(k, y_k) -> DAC;  guard;  RunEstimator::sample(k, u_k, y_k)
//   (Estimator::step(u_{k-1}, y_k));  at a slot, theta_c (valid_from = k + D) through the gate.
// Divergence, the services' one policy (docs/services.md): a guard trip or a non-finite
// signal ends the run; an estimate out of bounds restarts the estimator and the run goes
// on. Offline, either makes the result `diverged` (what and when: the first of them).
// Runs (presets and explicit references): loop/run_spec.hpp.
// Pure: no I/O; wall time is measured by the caller-supplied clock (none here).

#include <cstdint>
#include <functional>
#include <map>
#include <memory>
#include <limits>
#include <optional>
#include <string>
#include <vector>

#include "config/service_config.hpp"
#include "control/plant_model.hpp"
#include "estimation/estimator.hpp"
#include "loop/closed_loop.hpp"
#include "loop/guard.hpp"
#include "loop/run_spec.hpp"
#include "loop/tracking.hpp"
#include "twin/twin.hpp"

namespace nanomrac::sim {


/// Uploaded waveform tables by id (scan::table_id): what a table run's axes name.
using WaveformTables = std::map<std::uint64_t, std::shared_ptr<const std::vector<double>>>;

struct SimConfig {
  loop::RunSpec experiment;  // reference, duration, payload schedule, adaptation, initial estimate
  twin::TwinParams twin;  // mode, noise, hysteresis...; before/after/change set from the experiment
  estimation::EstimatorConfig estimator;
  bool anti_windup = false;             // DAC limits +-(dac range x amp gain) with conditional integration
  int record_every = 1;                 // keep every n-th sample in the trace
  int theta_delay = 1;                  // D: a theta_c mapped at sample k applies from k + D (the services' valid_from)
  int harmonics = 0;                    // adaptive harmonic feedforward (0: off, the paper's scheme)
  double harmonic_rate = 20.0;          // its adaptation rate mu (1/s)
  int harmonic_first = 1;               // lowest odd harmonic corrected (3 leaves the fundamental to the MRC)
  double max_theta_jump = 0.5;          // the loop's theta_c gate (loop.max_theta_jump)
  loop::GuardLimits guard;              // the loop's safety guard: a trip ends the run (diverged)
  twin::StageParams stage = twin::two_axis_stage();  // a scan's stage beyond axis x (the stage section)
  WaveformTables tables;                // a table run's waveforms (the services' WaveformStore; mrac wave's files)
};
/// Throws std::invalid_argument naming the bad value.
void validate(const SimConfig& c);

/// y_true: the stage's true position (before sensor and ADC); y: the measured one (ADC).
struct Trace {
  std::vector<double> t, r, ym, y_true, y, u, b0, a1, a0;
};

using Tracking = loop::TrackingStats;

struct ParamTimes {
  std::optional<double> b0, a1, a0;
};

struct SimResult {
  control::PlantParameters truth_before, truth_after;
  bool has_change = false;
  double amplitude_before_v = 0.0, amplitude_after_v = 0.0;  // piezo voltage amplitude used for the truth
  control::PlantParameters final_estimate, mean_last_second;
  ParamTimes convergence, convergence_after_change;
  Tracking tracking;  // last second, e = y - y_m (y: the measured position, the ADC sample)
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
/// The closed-loop core's configuration for an experiment (DAC limits from the twin when
/// anti-windup is on): shared with the loop service so that both build the same core.
loop::CoreConfig core_config(const SimConfig& c, loop::ApplyPolicy policy = loop::ApplyPolicy::kAtValidFrom);
/// The estimator's configuration for a run: W2 of the pre-filter on the reference's
/// fundamental (eq. 11).
estimation::EstimatorConfig estimator_config(const SimConfig& c);

/// The offline twin of a run of this configuration: `mrac sim --config`, the services
/// (the twin, the core and the estimator they build) and the tests that prove a
/// distributed run equals it.
SimConfig from_config(const config::ServiceConfig& c, const loop::RunSpec& run);

/// Runs the experiment. progress(fraction) is called about 100 times when set.
SimResult run(const SimConfig& c, const std::function<void(double)>& progress = {});

/// The twin's effective stage parameters seen at a given piezo-voltage amplitude: b0
/// scaled by the hysteresis describing gain G(A) (ideal: Table I unchanged).
control::PlantParameters effective_parameters(const twin::TwinParams& t, const control::PlantParameters& stage,
                                              double amplitude_v);

}  // namespace nanomrac::sim
