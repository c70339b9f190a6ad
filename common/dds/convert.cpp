#include "dds/convert.hpp"

#include <cmath>
#include <stdexcept>

#include <nlohmann/json.hpp>

#include "config/fields.hpp"

namespace nanomrac::dds {

static_assert(msg::kFlagDacSaturated == loop::kFlagDacSaturated && msg::kFlagThetaApplied == loop::kFlagThetaApplied,
              "SampleBlock flags differ between the IDL and the core");

namespace {
double hz(double omega) { return omega / (2.0 * M_PI); }

estimation::LawKind law_kind(const std::string& s) {
  try {
    return estimation::parse_law_kind(s);
  } catch (const std::invalid_argument& e) {
    throw std::invalid_argument(std::string("estimator.law: ") + e.what());
  }
}
}  // namespace

msg::Configuration to_msg(const config::ServiceConfig& c, std::uint64_t config_id) {
  msg::Configuration m;
  m.config_id(config_id);
  const auto& spec = c.estimator.spec;
  m.design().fc_hz(hz(spec.omega_c));
  m.design().fm_hz(hz(spec.omega_m));
  m.design().fl_hz(hz(spec.omega_l));
  m.design().fs_hz(spec.fs);
  auto& e = m.estimator();
  const auto& ec = c.estimator;
  e.law(estimation::to_string(ec.law.kind));
  e.prefilter(estimation::to_string(ec.prefilter.kind));
  for (int i = 0; i < 3; ++i) e.gamma()[i] = ec.law.gamma[i];
  e.k2(ec.prefilter.k2);
  e.w1_lo_hz(ec.prefilter.w1_lo_hz);
  e.w1_hi_hz(ec.prefilter.w1_hi_hz);
  m.twin().ideal(c.twin.mode == twin::TwinParams::Mode::kIdeal);
  auto& l = m.loop();
  l.clock(config::to_string(c.loop.clock));
  l.daq(c.loop.daq == config::LoopSettings::Daq::kTwin ? "twin" : "dds");
#define NANOMRAC_FIELD(sec, key, member, unit, range, doc) m.sec().key(config::to_wire(c.member));
#define NANOMRAC_FIELD_IN(sec, sub, key, member, unit, range, doc) m.sec().sub().key(config::to_wire(c.member));
#include "config/fields.def"
#undef NANOMRAC_FIELD
#undef NANOMRAC_FIELD_IN
  return m;
}

config::ServiceConfig from_msg(const msg::Configuration& m, const config::ServiceConfig& base) {
  config::ServiceConfig c = base;
  const auto& d = m.design();
  c.estimator.spec = control::DesignSpec::from_hz(d.fc_hz(), d.fm_hz(), d.fl_hz(), d.fs_hz());
  const auto& e = m.estimator();
  auto& ec = c.estimator;
  ec.law.kind = law_kind(e.law().to_string());
  ec.prefilter.kind = estimation::parse_prefilter_kind(e.prefilter().to_string());
  ec.law.gamma = {e.gamma()[0], e.gamma()[1], e.gamma()[2]};
  ec.prefilter.k2 = e.k2();
  ec.prefilter.w1_lo_hz = e.w1_lo_hz();
  ec.prefilter.w1_hi_hz = e.w1_hi_hz();
  c.twin.mode = m.twin().ideal() ? twin::TwinParams::Mode::kIdeal : twin::TwinParams::Mode::kTwin;
  const auto& l = m.loop();
  c.loop.clock = config::parse_clock(l.clock().to_string());
  const std::string daq = l.daq().to_string();
  if (daq == "twin") c.loop.daq = config::LoopSettings::Daq::kTwin;
  else if (daq == "dds") c.loop.daq = config::LoopSettings::Daq::kDds;
  else throw std::invalid_argument("loop.daq = '" + daq + "' is unknown (allowed: twin, dds)");
#define NANOMRAC_FIELD(sec, key, member, unit, range, doc) config::from_wire(c.member, m.sec().key());
#define NANOMRAC_FIELD_IN(sec, sub, key, member, unit, range, doc) config::from_wire(c.member, m.sec().sub().key());
#include "config/fields.def"
#undef NANOMRAC_FIELD
#undef NANOMRAC_FIELD_IN
  return c;
}

msg::RunSpec to_msg(const loop::RunSpec& s) {
  msg::RunSpec m;
  m.name(s.name);
  m.reference(loop::to_string(s.reference));
  m.amplitude_um(s.amplitude_um);
  m.fr_hz(s.fr_hz);
  m.duration_s(s.duration_s);
  m.payload_at_start(s.payload_at_start);
  m.change_time_s(s.change_time_s);
  m.adapt(s.adapt);
  m.initial_estimate_scale(s.initial_estimate_scale);
  m.has_initial_estimate(s.initial_estimate.has_value());
  if (s.initial_estimate) {
    m.initial_b0(s.initial_estimate->b0);
    m.initial_a1(s.initial_estimate->a1);
    m.initial_a0(s.initial_estimate->a0);
  }
  m.clock(s.clock ? config::to_string(*s.clock) : "");
  return m;
}

loop::RunSpec from_msg(const msg::RunSpec& m) {
  loop::RunSpec s;
  s.name = m.name().to_string();
  s.reference = loop::parse_reference_kind(m.reference().to_string());
  s.amplitude_um = m.amplitude_um();
  s.fr_hz = m.fr_hz();
  s.duration_s = m.duration_s();
  s.payload_at_start = m.payload_at_start();
  s.change_time_s = m.change_time_s();
  s.adapt = m.adapt();
  s.initial_estimate_scale = m.initial_estimate_scale();
  if (m.has_initial_estimate()) s.initial_estimate = control::PlantParameters{m.initial_b0(), m.initial_a1(), m.initial_a0()};
  if (!m.clock().to_string().empty()) s.clock = config::parse_clock(m.clock().to_string());
  return s;
}

msg::ControllerParams to_msg(std::uint64_t run_id, std::uint64_t seq, std::uint64_t valid_from,
                             const control::ThetaC& t, const control::PlantParameters& p, std::int64_t publish_ns) {
  msg::ControllerParams m;
  m.run_id(run_id);
  m.sequence_number(seq);
  m.valid_from(valid_from);
  static_assert(std::tuple_size_v<std::decay_t<decltype(m.theta1())>> == control::kThetaSize);
  for (int i = 0; i < control::kThetaSize; ++i) {
    m.theta1()[i] = t.theta1[i];
    m.theta2()[i] = t.theta2[i];
  }
  m.theta3(t.theta3);
  m.c0(t.c0);
  m.b0_hat(p.b0);
  m.a1_hat(p.a1);
  m.a0_hat(p.a0);
  m.publish_ns(static_cast<std::uint64_t>(publish_ns));
  return m;
}

msg::Estimates estimates_msg(std::uint64_t run_id, std::uint64_t k, const control::PlantParameters& p,
                             const estimation::Estimator& est, std::uint64_t gaps) {
  msg::Estimates e;
  e.run_id(run_id);
  e.k(k);
  e.b0(p.b0);
  e.a1(p.a1);
  e.a0(p.a0);
  e.normalised_error(est.law().normalised_error());
  e.theta_sequence((k + 1) / static_cast<std::uint64_t>(est.config().map_every));
  e.refusals(est.refusals());
  e.gaps(gaps);
  e.adapting(est.adapting());
  return e;
}

loop::ThetaProposal from_msg(const msg::ControllerParams& m) {
  loop::ThetaProposal p;
  p.run_id = m.run_id();
  p.seq = m.sequence_number();
  p.valid_from = m.valid_from();
  p.publish_ns = static_cast<std::int64_t>(m.publish_ns());
  for (int i = 0; i < control::kThetaSize; ++i) {
    p.theta.theta1[i] = m.theta1()[i];
    p.theta.theta2[i] = m.theta2()[i];
  }
  p.theta.theta3 = m.theta3();
  p.theta.c0 = m.c0();
  p.estimate = {m.b0_hat(), m.a1_hat(), m.a0_hat()};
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
