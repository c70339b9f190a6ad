#pragma once
// One YAML configuration shared by mrac-loop, mrac-estimator and mrac-plant, so that a
// distributed run and `mrac sim` run the same experiment. Every key is optional (the
// paper's values are the defaults); unknown keys and bad values are errors that name
// the key and the allowed range (std::invalid_argument).
//
//   dds:        {domain: 0, transport: udp}      # or $NANOMRAC_DOMAIN; transport udp | shm
//   experiment: {name: payload-step, duration: 10, amplitude: 3, fr: 50, change_time: 5}
//   design:     {fc: 1100, fm: 900, fl: 900, fs: 40000}
//   estimator:  {law: integral, prefilter: paper, map_every: 40, theta_delay: 400,
//                kappa: 2, alpha0: 0.001, gamma: [5e6, 5e1, 5e7], projection: false,
//                dead_zone: 0, initial_estimate_scale: 1}
//   twin:       {mode: twin, seed: 1}
//   loop:       {clock: lockstep, daq: dds, daq_timeout_ms: 1000, estimator_timeout_ms: 3000,
//                status_period_ms: 100, safe_u: 0, anti_windup: false,
//                rt: {lock_memory: true, cpu: -1, priority: 80, spin_us: 0}}

#include <string>

#include "rt/rt_bootstrap.hpp"
#include "sim/experiment.hpp"

namespace nanomrac::config {

struct LoopSettings {
  enum class Clock { kRealtime, kLockstep, kFreerun };
  enum class Daq { kTwin, kDds };
  Clock clock = Clock::kLockstep;
  Daq daq = Daq::kDds;
  int daq_timeout_ms = 1000;        // lockstep: no ADC sample for this long = plant lost (fault)
  int estimator_timeout_ms = 3000;  // lockstep: a due theta_c later than this = estimator lost
  int status_period_ms = 100;
  double safe_u = 0.0;              // DAC value on stop or fault (V)
  rt::RtOptions rt;
};

struct ServiceConfig {
  int domain = -1;  // -1: $NANOMRAC_DOMAIN or 0
  std::string transport = "udp";  // udp (robust to killed peers) | shm (Fast DDS defaults)
  [[nodiscard]] std::string participant_profile() const {
    return transport == "shm" ? "nanomrac_participant_shm" : "nanomrac_participant";
  }
  sim::SimConfig sim;
  LoopSettings loop;
  ServiceConfig();  // the paper's values; theta_delay = 400 samples (10 ms)
};

/// Defaults overlaid with the file (empty path: defaults only).
ServiceConfig load_service_config(const std::string& path);
void validate(const ServiceConfig& c);
const char* to_string(LoopSettings::Clock c) noexcept;

}  // namespace nanomrac::config
