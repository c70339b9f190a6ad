#pragma once
// The configuration of a nanomrac stage, split by concern, each part with the paper's
// values as defaults (DesignSpec::paper(), EstimatorConfig, TwinParams, RunSpec: the one
// place of each default), loadable from YAML (here) and from its DDS message
// (common/dds/convert.hpp). mrac-loop, mrac-estimator and mrac-plant share it, so that a
// distributed run and `mrac sim` run the same experiment. Every key is optional; unknown
// keys and bad values are errors that name the key and the allowed range
// (std::invalid_argument).
//
//   dds:        {domain: 0, transport: udp}      # or $NANOMRAC_DOMAIN; transport udp | shm
//   experiment: {name: payload-step, reference: triangle, duration: 10, amplitude: 3, fr: 50,
//                change_time: 5, payload_at_start: false, adapt: true,
//                initial_estimate_scale: 1, initial_estimate: [b0, a1, a0]}   # the run
//   design:     {fc: 1100, fm: 900, fl: 900, fs: 40000}
//   estimator:  {law: integral, prefilter: paper, map_every: 40, theta_delay: 400,
//                kappa: 2, alpha0: 0.001, gamma: [5e6, 5e1, 5e7], projection: false,
//                dead_zone: 0}
//   twin:       {mode: twin, seed: 1}
//   loop:       {clock: lockstep, daq: dds, daq_timeout_ms: 1000, estimator_timeout_ms: 3000,
//                status_period_ms: 100, safe_u: 0, anti_windup: false, harmonics: 0,
//                guard: {max_error_um: 2, max_error_ms: 20, max_position_um: 50, max_saturation_ms: 100},
//                rt: {lock_memory: true, cpu: -1, priority: 80, spin_us: 0}}

#include <string>

#include "estimation/estimator.hpp"
#include "loop/guard.hpp"
#include "loop/run_spec.hpp"
#include "rt/rt_bootstrap.hpp"
#include "sim/experiment.hpp"
#include "twin/twin.hpp"

namespace nanomrac::config {

struct DdsSettings {
  int domain = -1;                // -1: $NANOMRAC_DOMAIN or 0
  std::string transport = "udp";  // udp (robust to killed peers) | shm (Fast DDS defaults)
  [[nodiscard]] std::string participant_profile() const {
    return transport == "shm" ? "nanomrac_participant_shm" : "nanomrac_participant";
  }
};

struct LoopSettings {
  using Clock = loop::Clock;
  enum class Daq { kTwin, kDds };
  Clock clock = Clock::kLockstep;
  Daq daq = Daq::kDds;
  int daq_timeout_ms = 1000;        // no ADC sample for this long = plant lost (fault)
  int estimator_timeout_ms = 3000;  // no theta_c (lockstep: a due one) for this long = estimator lost
  int status_period_ms = 100;
  double safe_u = 0.0;              // DAC value when inactive, on stop and on a fault (V)
  bool anti_windup = false;         // DAC limits with conditional integration (the paper's future work)
  int harmonics = 0;                // adaptive harmonic feedforward on this many odd harmonics (0: off)
  double harmonic_rate = 20.0;
  int harmonic_first = 1;
  loop::GuardLimits guard;          // tracking-error, position and saturation bounds (loop/guard.hpp)
  rt::RtOptions rt;
};

struct ServiceConfig {
  DdsSettings dds;
  estimation::EstimatorConfig estimator;  // design (Table II), pre-filter, law, map_every
  int theta_delay = 400;                  // D: valid_from = k + D (10 ms; lockstep needs >= 400)
  twin::TwinParams twin;
  LoopSettings loop;
  loop::RunSpec run;                      // the YAML's experiment: the run a one-shot start uses
};

/// Defaults overlaid with the file (empty path: defaults only).
ServiceConfig load_service_config(const std::string& path);
/// The same from YAML text (`where` names it in errors).
ServiceConfig parse_service_config(const std::string& yaml, const std::string& where);
/// Everything but the run (which is validated when it starts).
void validate(const ServiceConfig& c);
void validate_run(const ServiceConfig& c, const loop::RunSpec& run);
const char* to_string(LoopSettings::Clock c) noexcept;
LoopSettings::Clock parse_clock(const std::string& s);

/// The offline twin of a run of this configuration: `mrac sim --config` and the tests
/// that prove a distributed run equals it.
sim::SimConfig to_sim(const ServiceConfig& c, const loop::RunSpec& run);

}  // namespace nanomrac::config
