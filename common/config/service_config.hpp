#pragma once
// The configuration of a nanomrac stage, split by concern, each part with the paper's
// values as defaults (DesignSpec::paper(), EstimatorConfig, TwinParams, RunSpec: the one
// place of each default), loadable from YAML (here) and from its DDS message
// (common/dds/convert.hpp). mrac-loop, mrac-estimator and mrac-plant share it, so that a
// distributed run and `mrac sim` run the same experiment. Every key is optional; unknown
// keys and bad values are errors that name the key and the allowed range
// (std::invalid_argument). The keys of dds, design, estimator, twin and loop, with unit,
// range and doc: common/config/fields.def (`mrac config keys`, docs/configuration.md).
// The experiment section is the run (loop::RunSpec):
//   experiment.name (payload-step)          payload-step | stationary-1 | stationary-2 | stationary-3
//   experiment.reference (triangle)         triangle | sine
//   experiment.duration (10 s)              (0, 86400] s, >= one sample; 0 = until stopped (services)
//   experiment.amplitude (3 um)             (0, 100] um;  experiment.fr (50 Hz): (0, 1000] Hz
//   experiment.change_time (5 s)            [0, duration) s when given (inf: never);  payload_at_start (false), adapt (true)
//   experiment.initial_estimate_scale (1)   (0, 10];  initial_estimate [b0, a1, a0]: as design.plant
// The plant parameters where they are given (b0, a1, a0): (0, 1e12], (0, 1e6], (0, 1e11].

#include <string>
#include <utility>
#include <vector>

#include "estimation/estimator.hpp"
#include "loop/guard.hpp"
#include "loop/run_spec.hpp"
#include "rt/rt_bootstrap.hpp"
#include "twin/stage.hpp"
#include "twin/twin.hpp"

namespace nanomrac::config {

struct DdsSettings {
  int domain = -1;                // -1: $NANOMRAC_DOMAIN or 0
  std::string transport = "udp";  // udp (robust to killed peers) | shm (Fast DDS defaults)
  // "" (multicast discovery, or $NANOMRAC_DISCOVERY_SERVERS) | "[ID@]IP:PORT[,...]": a
  // client of these Fast DDS discovery servers (checked by dds::parse_discovery_servers).
  std::string discovery_servers;
  // DDS Security (docs/security.md): a deploy/make_dds_pki.sh directory and the identity
  // in it this process uses; both empty: off (or $NANOMRAC_DDS_SECURITY = "DIR:IDENTITY").
  std::string security_dir, security_identity;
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
  double max_theta_jump = 0.5;      // the theta_c gate's largest relative change at once (loop/theta_gate.hpp)
  loop::GuardLimits guard;          // tracking-error, position and saturation bounds (loop/guard.hpp)
  rt::RtOptions rt;
};

struct ServiceConfig {
  DdsSettings dds;
  estimation::EstimatorConfig estimator;  // design (Table II), pre-filter, law, map_every
  int theta_delay = 400;                  // D: valid_from = k + D (10 ms; lockstep needs >= 400)
  twin::TwinParams twin;
  // The scanning stage beyond axis x (the stage section): axis y's plant, the coupling and the
  // sample (axis[0] is unused: axis x is `twin` with Table I; surface always engaged).
  twin::StageParams stage = twin::two_axis_stage();
  LoopSettings loop;
  loop::RunSpec run;                      // the YAML's experiment: the run a one-shot start uses
};

/// Defaults overlaid with the file (empty path: defaults only).
ServiceConfig load_service_config(const std::string& path);
/// The same from YAML text (`where` names it in errors).
ServiceConfig parse_service_config(const std::string& yaml, const std::string& where);
/// Everything but the run (which is validated when it starts).
void validate(const ServiceConfig& c);
/// What a valid configuration leaves unsafe, one line each naming the key and its value: a
/// guard bound at 0 (that guard off), a DAQ or estimator timeout above kSafeTimeoutMs (a
/// lost plant or estimator noticed that late), |safe_u| above kSafeUMaxV (the stage pushed
/// off its rest position whenever it is stopped or faulted). The gateway applies such a
/// configuration only for an admin, audits the list and shows it in every status.
inline constexpr double kSafeTimeoutMs = 10000.0;
inline constexpr double kSafeUMaxV = 1.0;
[[nodiscard]] std::vector<std::string> unsafe_settings(const ServiceConfig& c);
/// A run's checks beyond its spec's own: lockstep's theta_delay, and check_realtime_daq.
void validate_run(const ServiceConfig& c, const loop::RunSpec& run);
/// A realtime loop waits for its DAQ every period: over the DDS DAQ (a round trip to
/// mrac-plant per sample) that needs a period of at least kDdsDaqRealtimeMinPeriodUs — about
/// 20 times the mean round trip measured on an idle 2-core host (docs/benchmarks.md), for
/// its tail. Throws std::invalid_argument naming `what` (the key that chose the clock), the
/// period and what to use instead.
inline constexpr double kDdsDaqRealtimeMinPeriodUs = 1000.0;
void check_realtime_daq(const ServiceConfig& c, loop::Clock clock, const std::string& what);
const char* to_string(LoopSettings::Clock c) noexcept;
LoopSettings::Clock parse_clock(const std::string& s);
const char* to_string(LoopSettings::Daq d) noexcept;

/// The configuration as YAML text that parse_service_config() reads back to the same
/// values (every key written, doubles with 17 significant digits), the run as its
/// experiment section: what a recording attaches as configuration.yaml. A change time at
/// or after the end of the run, which never happens, is written as .inf (never).
std::string to_yaml(const ServiceConfig& c, const loop::RunSpec& run);

/// Each run key (common/config/run_fields.def) with its value as the YAML writes it (the
/// preset as its name; an optional key not given left out): a recording's run metadata.
std::vector<std::pair<std::string, std::string>> run_texts(const loop::RunSpec& s);

}  // namespace nanomrac::config
