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

/// One mapping slot: the estimate at sample k (with the law's normalised error) and the
/// theta_c mapped from it, applying from valid_from (mrac-estimator).
msg::ThetaSlot to_slot(std::uint64_t seq, std::uint64_t valid_from, std::uint64_t k, const control::ThetaC& t,
                       const control::PlantParameters& estimate, double normalised_error);
/// Appends a slot to `m` (false, unchanged, when it holds kThetaSlots already).
bool add_slot(msg::ControllerParams& m, const msg::ThetaSlot& s);
/// A message of the one slot `s` (tools and tests that send a single theta_c).
msg::ControllerParams to_msg(std::uint64_t run_id, const msg::ThetaSlot& s, std::int64_t publish_ns = 0);
/// Slot i of `m` (i < m.count()) as the loop's proposal, with the message's run id and
/// publication time.
loop::ThetaProposal from_msg(const msg::ControllerParams& m, std::size_t i);
/// The valid slots of `m` (count clamped to kThetaSlots: a count beyond it is a sender's
/// error, the excess ignored).
[[nodiscard]] std::size_t slot_count(const msg::ControllerParams& m) noexcept;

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
