#pragma once
// The one place where DDS messages (idl/nanomrac.idl) and domain objects meet. Lossless
// for every number (doubles copied), so that a configuration or a run spec that crossed
// DDS gives the same run as the original (tested by round trips). from_msg() throws
// std::invalid_argument naming the field when an enum holds an unknown (or, where the
// domain has no default, an unspecified) value;
// ranges are checked by config::validate / validate_run as for YAML.

#include <cstdint>
#include <string>

#include "config/service_config.hpp"
#include "estimation/estimator.hpp"
#include "idl/nanomrac.h"
#include "loop/theta_gate.hpp"

namespace nanomrac::dds {

msg::Configuration to_msg(const config::ServiceConfig& c, std::uint64_t config_id = 0);
/// The configuration parts of `base` (dds settings, rt options, the run) are kept.
config::ServiceConfig from_msg(const msg::Configuration& m, const config::ServiceConfig& base = {});

msg::RunSpec to_msg(const loop::RunSpec& s);
loop::RunSpec from_msg(const msg::RunSpec& m);

msg::ControllerParams to_msg(std::uint64_t run_id, std::uint64_t seq, std::uint64_t valid_from,
                             const control::ThetaC& t, const control::PlantParameters& estimate,
                             std::int64_t publish_ns);
loop::ThetaProposal from_msg(const msg::ControllerParams& m);

/// The estimate published at slot k with the estimator's health (mrac-estimator; mrac
/// replay builds the same from a recording).
msg::Estimates estimates_msg(std::uint64_t run_id, std::uint64_t k, const control::PlantParameters& p,
                             const estimation::Estimator& e, std::uint64_t gaps);

/// The run summary as one JSON object (mrac-loop --run --json, mrac ctl run --json).
std::string to_json(const msg::RunSummary& s, int indent = 2);

const char* to_string(msg::NodeState s) noexcept;
const char* to_string(msg::CommandKind k) noexcept;
/// "completed" | "stopped" | "fault" | "aborted" | "lost" ("" not ended): the text of a run's end.
const char* to_string(msg::RunEnd e) noexcept;

/// The clock's wire enum (CLOCK_MODE_UNSPECIFIED: none, a run's "the configured clock").
msg::ClockMode to_msg(config::LoopSettings::Clock c) noexcept;
/// Throws std::invalid_argument naming `key` for CLOCK_MODE_UNSPECIFIED or an unknown value.
config::LoopSettings::Clock from_msg(msg::ClockMode c, const char* key);
/// The text of a wire clock ("lockstep", ...; "" unspecified): logs, recordings' metadata.
const char* to_string(msg::ClockMode c) noexcept;
/// "triangle" | "sine" ("" unspecified); "viewer" | "operator" | "admin" ("-" none).
const char* to_string(msg::Reference r) noexcept;
const char* to_string(msg::Role r) noexcept;

}  // namespace nanomrac::dds
