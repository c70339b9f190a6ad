#include "dds/convert.hpp"

#include <algorithm>
#include <cmath>
#include <stdexcept>

#include <nlohmann/json.hpp>

#include "config/field_codec.hpp"

namespace nanomrac::dds {

static_assert(msg::kFlagDacSaturated == loop::kFlagDacSaturated && msg::kFlagThetaApplied == loop::kFlagThetaApplied,
              "SampleBlock flags differ between the IDL and the core");

namespace {
// A configuration enum and its wire enum (their numbers: config/enums.hpp).
template <class W, config::ConfigEnum E>
W wire(E e) noexcept {
  return static_cast<W>(config::wire_number(e));
}
template <config::ConfigEnum E, class W>
E domain(W w, const char* key, E unspecified) {
  return config::from_wire_number<E>(key, static_cast<int>(w)).value_or(unspecified);
}
}  // namespace

msg::ClockMode to_msg(config::LoopSettings::Clock c) noexcept { return wire<msg::ClockMode>(c); }

config::LoopSettings::Clock from_msg(msg::ClockMode c, const char* key) {
  if (const auto clock = config::from_wire_number<config::LoopSettings::Clock>(key, static_cast<int>(c))) return *clock;
  throw std::invalid_argument(std::string(key) + " = 0 (CLOCK_MODE_UNSPECIFIED) on the wire: a clock is required here");
}

// The texts of the wire's reference and clock are the domain's (loop::to_string,
// config::to_string), through the one mapping above.
const char* to_string(msg::Reference r) noexcept {
  if (r == msg::REFERENCE_UNSPECIFIED) return "";
  if (r != msg::REFERENCE_TRIANGLE && r != msg::REFERENCE_SINE) return "?";
  return loop::to_string(domain(r, "reference", loop::ReferenceKind::kTriangle));
}

const char* to_string(msg::Role r) noexcept {
  switch (r) {
    case msg::ROLE_NONE: return "-";
    case msg::ROLE_VIEWER: return "viewer";
    case msg::ROLE_OPERATOR: return "operator";
    case msg::ROLE_ADMIN: return "admin";
  }
  return "?";
}

const char* to_string(msg::ClockMode c) noexcept {
  if (c == msg::CLOCK_MODE_UNSPECIFIED) return "";
  if (c != msg::CLOCK_MODE_REALTIME && c != msg::CLOCK_MODE_LOCKSTEP && c != msg::CLOCK_MODE_FREERUN) return "?";
  return config::to_string(from_msg(c, "clock"));
}

// Every key of fields.def but the local ones, each into its member of the same name.
msg::Configuration to_msg(const config::ServiceConfig& c, std::uint64_t config_id) {
  msg::Configuration m;
  m.config_id(config_id);
#define NANOMRAC_FIELD(sec, key, ref, unit, range, doc) \
  m.sec().key(config::to_wire<std::remove_cvref_t<decltype(m.sec().key())>>(config::field_value(ref)));
#define NANOMRAC_FIELD_IN(sec, sub, key, ref, unit, range, doc) \
  m.sec().sub().key(config::to_wire<std::remove_cvref_t<decltype(m.sec().sub().key())>>(config::field_value(ref)));
#define NANOMRAC_LOCAL(sec, key, ref, unit, range, doc)
#define NANOMRAC_LOCAL_IN(sec, sub, key, ref, unit, range, doc)
#include "config/fields.def"
  return m;
}

// The local keys stay base's; an UNSPECIFIED enum keeps base's value.
config::ServiceConfig from_msg(const msg::Configuration& m, const config::ServiceConfig& base) {
  config::ServiceConfig c = base;
#define NANOMRAC_FIELD(sec, key, ref, unit, range, doc) config::from_wire(ref, m.sec().key(), #sec "." #key);
#define NANOMRAC_FIELD_IN(sec, sub, key, ref, unit, range, doc) \
  config::from_wire(ref, m.sec().sub().key(), #sec "." #sub "." #key);
#define NANOMRAC_LOCAL(sec, key, ref, unit, range, doc)
#define NANOMRAC_LOCAL_IN(sec, sub, key, ref, unit, range, doc)
#include "config/fields.def"
  return c;
}

// A whole run, each key of run_fields.def into its member of the same name.
msg::RunSpec to_msg(const loop::RunSpec& s) {
  msg::RunSpec m;
#define NANOMRAC_RUN(key, ref, unit, range, doc) \
  m.key(config::to_wire<std::remove_cvref_t<decltype(m.key())>>(config::field_value(ref)));
#include "config/run_fields.def"
  return m;
}

loop::RunSpec from_msg(const msg::RunSpec& m) {
  loop::RunSpec s;
#define NANOMRAC_RUN(key, ref, unit, range, doc) config::from_wire(ref, m.key(), "experiment." #key);
#include "config/run_fields.def"
  return s;
}

msg::ThetaSlot to_slot(std::uint64_t seq, std::uint64_t valid_from, std::uint64_t k, const control::ThetaC& t,
                       const control::PlantParameters& p, double normalised_error) {
  msg::ThetaSlot s;
  s.sequence_number(seq);
  s.valid_from(valid_from);
  s.k(k);
  static_assert(std::tuple_size_v<std::decay_t<decltype(s.theta1())>> == control::kThetaSize);
  for (int i = 0; i < control::kThetaSize; ++i) {
    s.theta1()[i] = t.theta1[i];
    s.theta2()[i] = t.theta2[i];
  }
  s.theta3(t.theta3);
  s.c0(t.c0);
  s.b0(p.b0);
  s.a1(p.a1);
  s.a0(p.a0);
  s.normalised_error(normalised_error);
  return s;
}

bool add_slot(msg::ControllerParams& m, const msg::ThetaSlot& s) {
  static_assert(std::tuple_size_v<std::decay_t<decltype(m.slots())>> == msg::kThetaSlots);
  if (m.count() >= msg::kThetaSlots) return false;
  m.slots()[m.count()] = s;
  m.count(m.count() + 1);
  return true;
}

msg::ControllerParams to_msg(std::uint64_t run_id, const msg::ThetaSlot& s, std::int64_t publish_ns) {
  msg::ControllerParams m;
  m.run_id(run_id);
  add_slot(m, s);
  m.adapting(true);
  m.publish_ns(static_cast<std::uint64_t>(publish_ns));
  return m;
}

std::size_t slot_count(const msg::ControllerParams& m) noexcept {
  return std::min<std::size_t>(m.count(), msg::kThetaSlots);
}

loop::ThetaProposal from_msg(const msg::ControllerParams& m, std::size_t i) {
  const msg::ThetaSlot& s = m.slots()[i];
  loop::ThetaProposal p;
  p.run_id = m.run_id();
  p.seq = s.sequence_number();
  p.valid_from = s.valid_from();
  p.publish_ns = static_cast<std::int64_t>(m.publish_ns());
  for (int q = 0; q < control::kThetaSize; ++q) {
    p.theta.theta1[q] = s.theta1()[q];
    p.theta.theta2[q] = s.theta2()[q];
  }
  p.theta.theta3 = s.theta3();
  p.theta.c0 = s.c0();
  p.estimate = {s.b0(), s.a1(), s.a0()};
  return p;
}

std::string to_json(const msg::RunSummary& s, int indent) {
  using nlohmann::json;
  std::vector<std::uint64_t> late(s.late_hist().begin(), s.late_hist().end());
  const json j = {
      {"run_id", s.run_id()},
      {"end", to_string(s.end())},
      {"reason", s.reason().to_string()},
      {"samples", s.samples()},
      {"tracking", {{"window", s.window().to_string()}, {"rmse_um", s.rmse_um()}, {"rmse_rel", s.rmse_rel()},
                    {"max_err_um", s.max_err_um()}, {"max_err_rel", s.max_err_rel()}}},
      {"theta_c", {{"sequence_in_force", s.theta_sequence()}, {"applied", s.theta_applied()},
                   {"refusals", s.theta_refusals()}, {"estimator_losses", s.estimator_losses()}}},
      {"data_plane", {{"ring_drops", s.ring_drops()}, {"blocks_published", s.blocks_published()}}},
      {"overruns", s.overruns()},
      {"late_wakeups_hist", late},
      {"compute_us", {{"p50", s.compute_p50_us()}, {"p99", s.compute_p99_us()}, {"max", s.compute_max_us()}}},
      {"theta_latency_us", {{"p50", s.theta_latency_p50_us()}, {"p99", s.theta_latency_p99_us()},
                            {"definition", "estimator publish -> applied in the RT loop (log2 bins)"}}},
      {"saturations", s.saturations()}};
  return j.dump(indent);
}

const char* to_string(msg::NodeState s) noexcept {
  switch (s) {
    case msg::STATE_UNCONFIGURED: return "unconfigured";
    case msg::STATE_INACTIVE: return "inactive";
    case msg::STATE_ACTIVE: return "active";
    case msg::STATE_FAULT: return "fault";
    case msg::STATE_FINALIZED: return "finalized";
  }
  return "?";
}

const char* to_string(msg::RunEnd e) noexcept {
  switch (e) {
    case msg::RUN_END_UNSPECIFIED: return "";
    case msg::RUN_END_COMPLETED: return "completed";
    case msg::RUN_END_STOPPED: return "stopped";
    case msg::RUN_END_FAULT: return "fault";
    case msg::RUN_END_ABORTED: return "aborted";
    case msg::RUN_END_LOST: return "lost";
  }
  return "?";
}

const char* to_string(msg::CommandKind k) noexcept {
  switch (k) {
    case msg::CMD_CONFIGURE: return "configure";
    case msg::CMD_START_RUN: return "start-run";
    case msg::CMD_STOP_RUN: return "stop-run";
    case msg::CMD_ABORT: return "abort";
    case msg::CMD_CLEAR_FAULT: return "clear-fault";
    case msg::CMD_SET_PAYLOAD: return "set-payload";
    case msg::CMD_FREEZE_ADAPTATION: return "freeze-adaptation";
    case msg::CMD_RESUME_ADAPTATION: return "resume-adaptation";
    case msg::CMD_RESET_ESTIMATOR: return "reset-estimator";
    case msg::CMD_RECORD_START: return "record-start";
    case msg::CMD_RECORD_STOP: return "record-stop";
  }
  return "?";
}

}  // namespace nanomrac::dds
