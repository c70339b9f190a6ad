#include "lab_service.hpp"

#include <fcntl.h>
#include <sys/stat.h>
#include <unistd.h>

#include <algorithm>
#include <cerrno>
#include <cmath>
#include <cstring>
#include <thread>

#include <spdlog/spdlog.h>
#include <yaml-cpp/yaml.h>

#include "config/yaml_file.hpp"
#include "control/grid_search.hpp"
#include "dds/convert.hpp"
#include "lab/convert.hpp"

namespace nanomrac::gateway {

using grpc::Status;
using grpc::StatusCode;
using Clock = std::chrono::steady_clock;

namespace {

constexpr std::size_t kMaxRequestId = 128;
constexpr int kBatchSamples = 1000;                  // samples per SampleBatch (at least)
constexpr std::chrono::milliseconds kBatchAge{10};   // or what came within this time

Status invalid(const std::string& m) { return {StatusCode::INVALID_ARGUMENT, m}; }
Status precondition(const std::string& m) { return {StatusCode::FAILED_PRECONDITION, m}; }
Status unavailable(const std::string& m) { return {StatusCode::UNAVAILABLE, m}; }

// Every double finite, every enum known (lab::check_fields), as a status.
Status check_request(const google::protobuf::Message& m) {
  try {
    lab::check_fields(m, "");
    return Status::OK;
  } catch (const std::invalid_argument& e) {
    return invalid(e.what());
  }
}

const char* code_name(StatusCode c) { return lab::status_code_name(static_cast<int>(c)); }

v1::NodeState to_proto(msg::NodeState s) { return static_cast<v1::NodeState>(static_cast<int>(s) + 1); }
v1::Fault to_proto(msg::FaultCode f) { return static_cast<v1::Fault>(static_cast<int>(f) + 1); }
v1::RunEnd run_end(const std::string& e) {
  if (e == "completed") return v1::RUN_END_COMPLETED;
  if (e == "stopped") return v1::RUN_END_STOPPED;
  if (e == "fault") return v1::RUN_END_FAULT;
  if (e == "aborted") return v1::RUN_END_ABORTED;
  if (e == "lost") return v1::RUN_END_LOST;
  return v1::RUN_END_UNSPECIFIED;
}

// Time left before the caller's deadline, capped.
std::chrono::milliseconds remaining(const grpc::ServerContext* ctx, std::chrono::milliseconds cap) {
  const auto deadline = ctx->deadline();
  if (deadline == std::chrono::system_clock::time_point::max()) return cap;
  const auto left = std::chrono::duration_cast<std::chrono::milliseconds>(deadline - std::chrono::system_clock::now());
  return std::min(left, cap);
}

void fill_lease(const LeaseManager::View& v, v1::Lease* out) {
  out->set_held(v.held);
  out->set_holder(v.holder);
  out->set_lease_id(v.lease_id);
  out->set_expires_in_s(std::max(0.0, v.expires_in_s));
  out->set_acquired_unix_ms(v.acquired_unix_ms);
}

void fill_summary(const msg::RunSummary& s, const std::optional<msg::Estimates>& est, v1::RunSummary* o) {
  o->set_end(run_end(s.end().to_string()));
  o->set_reason(s.reason().to_string());
  o->set_samples(s.samples());
  o->set_window(s.window().to_string());
  o->set_rmse_um(s.rmse_um());
  o->set_rmse_rel(s.rmse_rel());
  o->set_max_err_um(s.max_err_um());
  o->set_max_err_rel(s.max_err_rel());
  o->set_theta_applied(s.theta_applied());
  o->set_theta_sequence(s.theta_sequence());
  o->set_theta_refusals(s.theta_refusals());
  o->set_estimator_losses(s.estimator_losses());
  o->set_ring_drops(s.ring_drops());
  o->set_blocks_published(s.blocks_published());
  o->set_overruns(s.overruns());
  o->set_saturations(s.saturations());
  o->set_compute_p50_us(s.compute_p50_us());
  o->set_compute_p99_us(s.compute_p99_us());
  o->set_compute_max_us(s.compute_max_us());
  o->set_theta_latency_p50_us(s.theta_latency_p50_us());
  o->set_theta_latency_p99_us(s.theta_latency_p99_us());
  if (est) {
    o->mutable_final_estimate()->set_b0(est->b0());
    o->mutable_final_estimate()->set_a1(est->a1());
    o->mutable_final_estimate()->set_a0(est->a0());
  }
}

// The configuration in force as domain object, for run validation.
std::optional<config::ServiceConfig> in_force(const StageSnapshot& s) {
  if (!s.config || s.config->config_id() == 0) return std::nullopt;
  try {
    return dds::from_msg(*s.config);
  } catch (const std::exception&) {
    return std::nullopt;
  }
}

}  // namespace

LabService::LabService(StageLink& link, TokenStore tokens, ServiceLimits limits, std::string recordings_dir)
    : link_(link),
      tokens_(std::move(tokens)),
      guard_(limits.auth),
      limits_(limits),
      recordings_(std::move(recordings_dir)),
      heavy_(limits.design_workers, limits.design_waiting) {
  spdlog::info("mrac-gateway: design queries on {} thread(s) at {}, at most {} waiting", heavy_.workers(),
               heavy_.priority(), heavy_.max_waiting());
}

// ---------------------------------------------------------------- common

Status LabService::authenticate(grpc::ServerContext* ctx, Role need, Caller& out, const char* method,
                                const std::string& request_id) const {
  Status st = check_token(ctx, need, out);
  if (st.ok()) return st;
  // Every refused call is audited (the log line always; the DDS audit topic, whose history
  // keeps the last 256 entries, only for the first few failures of a client host in the
  // window and for a lockout, so that unauthenticated calls cannot flush it).
  const bool unauthenticated = st.error_code() == StatusCode::UNAUTHENTICATED;
  bool to_dds = !unauthenticated;
  if (unauthenticated && !out.locked_out) {
    const AuthGuard::Failure f = guard_.fail(peer_host(out.peer));
    to_dds = f.audit || f.locked;
    if (f.locked)
      st = Status(StatusCode::UNAUTHENTICATED,
                  st.error_message() + "; " + std::to_string(f.count) + " failed authentications from " +
                      peer_host(out.peer) + " within " + std::to_string(guard_.policy().window.count()) +
                      " s: locked out for " + std::to_string(guard_.policy().lockout.count()) + " s");
  }
  audit(out, method, request_id, st, Outcome{}, to_dds);
  return st;
}

Status LabService::check_token(grpc::ServerContext* ctx, Role need, Caller& out) const {
  out.peer = ctx->peer().substr(0, 64);
  if (const double s = guard_.locked_for(peer_host(out.peer)); s > 0) {
    out.locked_out = true;
    return {StatusCode::UNAUTHENTICATED, "locked out for " + std::to_string(static_cast<int>(s) + 1) +
                                             " s more: too many failed authentications from " + peer_host(out.peer)};
  }
  const auto& md = ctx->client_metadata();
  const auto it = md.find("authorization");
  if (it == md.end())
    return {StatusCode::UNAUTHENTICATED, "no token: send 'authorization: Bearer <token>' metadata"};
  if (md.count("authorization") != 1) return {StatusCode::UNAUTHENTICATED, "more than one authorization header"};
  const std::string_view header(it->second.data(), it->second.size());
  const std::string_view token = bearer_token(header);
  if (token.empty()) return {StatusCode::UNAUTHENTICATED, "the authorization header is not 'Bearer <token>'"};
  const auto who = tokens_.find(token);
  if (!who) return {StatusCode::UNAUTHENTICATED, "unknown token"};  // never echo it
  out.who = *who;
  if (static_cast<int>(who->role) < static_cast<int>(need))
    return {StatusCode::PERMISSION_DENIED, "'" + who->name + "' has the role " + to_string(who->role) +
                                               "; this call needs " + to_string(need)};
  return Status::OK;
}

void LabService::audit(const Caller& c, const char* method, const std::string& request_id, const Status& st,
                       const Outcome& o, bool to_dds) const {
  const std::string who = c.who.name.empty() ? "(unauthenticated)" : c.who.name;
  const std::string detail = st.ok() ? o.detail : st.error_message();
  spdlog::info("audit: who={} role={} peer={} method={} request_id={} result={} {}", who,
               c.who.name.empty() ? "-" : to_string(c.who.role), c.peer, method,
               request_id.empty() ? "-" : request_id, code_name(st.error_code()), detail);
  msg::AuditEntry e;
  e.time_unix_ns(static_cast<std::uint64_t>(std::chrono::duration_cast<std::chrono::nanoseconds>(
                                                std::chrono::system_clock::now().time_since_epoch())
                                                .count()));
  e.who(who.substr(0, 64));
  e.role(c.who.name.empty() ? "-" : to_string(c.who.role));
  e.peer(c.peer.substr(0, 64));
  e.method(std::string(method).substr(0, 32));
  e.request_id(request_id.substr(0, 128));
  e.code(code_name(st.error_code()));
  e.detail(detail.substr(0, 256));
  e.run_id(o.run_id);
  e.config_id(o.config_id);
  if (to_dds) link_.audit(e);
}

template <typename Resp, typename Body>
Status LabService::mutate(grpc::ServerContext* ctx, const char* method, Role need, bool need_lease,
                          const std::string& request_id, Resp* resp, Body&& body, bool urgent) {
  Caller caller;
  Outcome o;
  Status st = authenticate(ctx, need, caller, method, request_id.substr(0, kMaxRequestId));
  if (!st.ok()) return st;  // audited there
  if (request_id.size() > kMaxRequestId ||
      std::any_of(request_id.begin(), request_id.end(), [](unsigned char ch) { return ch < 0x21 || ch > 0x7e; })) {
    st = invalid("request_id: at most 128 printable ASCII characters without spaces");
    audit(caller, method, request_id.substr(0, kMaxRequestId), st, o);
    return st;
  }
  std::lock_guard exec(urgent ? urgent_mu_ : mutation_mu_);
  const std::string key = caller.who.name + '\n' + method + '\n' + request_id;
  if (!request_id.empty()) {
    std::unique_lock cache(cache_mu_);
    if (auto it = done_.find(key); it != done_.end()) {
      resp->ParseFromString(it->second.response);
      st = Status(it->second.code, it->second.message);
      cache.unlock();
      o.detail = "repeated request: the first answer again (not executed twice)";
      audit(caller, method, request_id, st, o);
      return st;
    }
  }
  if (need_lease) {
    if (const std::string why = lease_.check(caller.who.name); !why.empty()) st = precondition(why);
  }
  if (st.ok()) st = body(caller, o);
  // Answers that depend on nothing done (authentication, a missing lease, UNAVAILABLE, an
  // expired deadline) are not remembered: a retry must be able to succeed.
  const bool remember = !request_id.empty() && st.error_code() != StatusCode::UNAVAILABLE &&
                        st.error_code() != StatusCode::DEADLINE_EXCEEDED &&
                        !(need_lease && st.error_code() == StatusCode::FAILED_PRECONDITION && o.detail.empty());
  if (remember) {
    std::lock_guard cache(cache_mu_);
    done_[key] = Cached{st.error_code(), st.error_message(), resp->SerializeAsString()};
    done_order_.push_back(key);
    while (done_order_.size() > limits_.idempotency_entries) {
      done_.erase(done_order_.front());
      done_order_.pop_front();
    }
  }
  audit(caller, method, request_id, st, o);
  return st;
}

Status LabService::command(grpc::ServerContext* ctx, msg::Command c, bool in_process_twin, v1::CommandResult* out,
                           Outcome& o, bool urgent) {
  const std::string responder = dds::responder_for(c.kind(), in_process_twin);
  const bool reachable = responder == "mrac-loop" ? link_.loop_reachable()
                                                  : link_.node_reachable(responder, std::chrono::milliseconds(2000));
  if (!reachable) return unavailable(responder + " is not reachable (no status from it): is it running?");
  if (remaining(ctx, limits_.command_timeout).count() <= 0)
    return {StatusCode::DEADLINE_EXCEEDED, "the deadline passed before the command was sent"};
  // Once sent, the reply is awaited in full even past the caller's deadline: the command
  // may have been executed, and its result is what a retry with the same request id must
  // get (mutate() keeps it), not a second execution or a guess.
  const auto timeout = limits_.command_timeout;
  const auto reply = link_.call(c, responder, timeout, urgent);
  if (!reply) return unavailable("no reply from " + responder + " within " + std::to_string(timeout.count()) + " ms");
  out->set_accepted(reply->accepted());
  out->set_responder(reply->responder().to_string());
  out->set_reason(reply->reason().to_string());
  out->set_state(to_proto(reply->state()));
  out->set_run_id(reply->run_id());
  out->set_config_id(reply->config_id());
  o.run_id = reply->run_id();
  o.config_id = reply->config_id();
  o.detail = responder + ": " + reply->reason().to_string();
  if (!reply->accepted()) return precondition(responder + " refused: " + reply->reason().to_string());
  return Status::OK;
}

// ---------------------------------------------------------------- status

void LabService::fill_status(v1::StageStatus* s, const std::string& who) {
  const StageSnapshot snap = link_.snapshot();
  const auto& l = snap.loop;
  s->set_loop_reachable(snap.loop_reachable);
  s->set_loop_status_age_s(snap.loop_age_s);
  if (snap.loop_seen) {
    s->set_state(to_proto(l.state()));
    s->set_fault(to_proto(l.fault()));
    s->set_reason(l.reason().to_string());
  }
  const std::uint64_t run = snap.run ? snap.run->info.run_id() : l.run_id();
  if (run != 0) s->set_run(lab::run_name(run));
  s->set_run_id(run);
  s->set_run_active(snap.run && snap.run->info.active() && !snap.run->summary);
  s->set_config_id(l.config_id());
  if (const auto cfg = in_force(snap))
    for (const auto& u : config::unsafe_settings(*cfg)) s->add_unsafe(u);
  // The loop's counters are of the run its status names: right after a start the newest
  // status may still be of the previous run, whose time and counters are not this run's
  // (they stay zero until the loop's first status of the new run).
  if (l.run_id() == run) {
    const double fs = snap.config ? snap.config->design().fs_hz() : control::kFsHz;
    s->set_run_time_s(fs > 0 ? static_cast<double>(l.k()) / fs : 0.0);
    auto* c = s->mutable_counters();
    c->set_k(l.k());
    c->set_overruns(l.overruns());
    for (auto v : l.late_hist()) c->add_late_histogram(v);
    c->set_compute_p50_us(l.compute_p50_us());
    c->set_compute_p99_us(l.compute_p99_us());
    c->set_compute_max_us(l.compute_max_us());
    c->set_saturations(l.saturations());
    c->set_theta_sequence(l.theta_sequence());
    c->set_theta_refusals(l.theta_refusals());
    c->set_ring_drops(l.ring_drops());
    c->set_blocks_published(l.blocks_published());
    s->set_estimator_alive(l.estimator_alive());
    s->set_rmse_um(l.rmse_um());
    s->set_max_err_um(l.max_err_um());
  }
  const auto now = Clock::now();
  for (const auto& n : snap.nodes) {
    auto* o = s->add_nodes();
    o->set_node(n.status.node().to_string());
    o->set_state(to_proto(n.status.state()));
    o->set_reason(n.status.reason().to_string());
    o->set_run_id(n.status.run_id());
    o->set_config_id(n.status.config_id());
    o->set_processed(n.status.processed());
    o->set_gaps(n.status.gaps());
    o->set_age_s(std::chrono::duration<double>(now - n.seen).count());
  }
  fill_lease(lease_.view(who), s->mutable_lease());
  if (snap.run && snap.run->last_estimate) {
    s->set_b0(snap.run->last_estimate->b0());
    s->set_a1(snap.run->last_estimate->a1());
    s->set_a0(snap.run->last_estimate->a0());
  }
}

Status LabService::GetStatus(grpc::ServerContext* ctx, const v1::GetStatusRequest* req, v1::StageStatus* resp) {
  Caller c;
  if (Status st = authenticate(ctx, Role::kViewer, c); !st.ok()) return st;
  if (Status st = check_request(*req); !st.ok()) return st;
  fill_status(resp, c.who.name);
  return Status::OK;
}

Status LabService::WatchStatus(grpc::ServerContext* ctx, const v1::WatchStatusRequest* req,
                               grpc::ServerWriter<v1::StageStatus>* w) {
  Caller c;
  if (Status st = authenticate(ctx, Role::kViewer, c); !st.ok()) return st;
  const std::uint32_t period = req->period_ms() == 0 ? 500 : req->period_ms();
  if (period < 50 || period > 60000)
    return invalid("period_ms = " + std::to_string(req->period_ms()) + " is out of range [50, 60000] (0: 500)");
  while (!ctx->IsCancelled() && !stopping_.load()) {
    const std::uint64_t seen = link_.version();
    v1::StageStatus s;
    fill_status(&s, c.who.name);
    if (!w->Write(s)) break;
    // At the period, or at once when the state changes (in slices, to notice a cancel).
    const auto until = Clock::now() + std::chrono::milliseconds(period);
    while (Clock::now() < until && link_.version() == seen && !ctx->IsCancelled() && !stopping_.load())
      link_.wait_change(seen, std::min<std::chrono::milliseconds>(
                                  std::chrono::milliseconds(100),
                                  std::chrono::duration_cast<std::chrono::milliseconds>(until - Clock::now()) +
                                      std::chrono::milliseconds(1)));
  }
  return Status::OK;
}

// ---------------------------------------------------------------- configuration

Status LabService::config_from(const v1::ConfigSource& src, const std::string& field, config::ServiceConfig& cfg,
                               std::optional<loop::RunSpec>& experiment) const {
  try {
    if (src.has_config()) {
      cfg = lab::from_proto(src.config(), field + ".config");
      return Status::OK;
    }
    if (src.source_case() == v1::ConfigSource::kYaml) {
      const std::string& text = src.yaml();
      if (text.size() > limits_.max_yaml_bytes)
        return invalid(field + ".yaml: " + std::to_string(text.size()) + " bytes is more than the limit of " +
                       std::to_string(limits_.max_yaml_bytes));
      cfg = config::parse_service_config(text, field + ".yaml");
      const YAML::Node root = config::parse_yaml(text, field + ".yaml");  // parsed fine just above
      if (root.IsMap() && root["dds"])
        return invalid(field + ".yaml: the dds section cannot be set through the gateway (it is each process's own)");
      if (root.IsMap() && root["loop"] && root["loop"]["rt"])
        return invalid(field + ".yaml: loop.rt cannot be set through the gateway (it is the loop process's own)");
      try {
        config::validate(cfg);
      } catch (const std::invalid_argument& e) {
        return invalid(field + ".yaml: " + e.what());
      }
      if (root.IsMap() && root["experiment"]) {
        try {
          config::validate_run(cfg, cfg.run);
        } catch (const std::invalid_argument& e) {
          return invalid(field + ".yaml: " + e.what());
        }
        experiment = cfg.run;
      }
      return Status::OK;
    }
    return invalid(field + ": neither config nor yaml is given");
  } catch (const std::invalid_argument& e) {
    return invalid(e.what());
  } catch (const YAML::Exception& e) {
    return invalid(field + ".yaml: invalid YAML: " + e.what());
  }
}

Status LabService::GetConfig(grpc::ServerContext* ctx, const v1::GetConfigRequest*, v1::Configuration* resp) {
  Caller c;
  if (Status st = authenticate(ctx, Role::kViewer, c); !st.ok()) return st;
  const StageSnapshot snap = link_.snapshot();
  if (!snap.loop_reachable) return unavailable("mrac-loop is not reachable: the configuration in force is unknown");
  const auto cfg = in_force(snap);
  if (!cfg) return precondition("the loop is unconfigured: apply a configuration first (ApplyConfig)");
  *resp = lab::to_proto(*cfg, snap.config->config_id());
  return Status::OK;
}

namespace {
// The design of a configuration's tuning for the stage of Table I case 1 (what `mrac
// design --fc .. --fm .. --fl .. --fs ..` analyses).
Status design_of(const config::ServiceConfig& cfg, v1::DesignReport* out) {
  design::DesignQuery q;
  const auto& s = cfg.estimator.spec;
  q.fc_hz = s.omega_c / (2 * M_PI);
  q.fm_hz = s.omega_m / (2 * M_PI);
  q.fl_hz = s.omega_l / (2 * M_PI);
  q.fs_hz = s.fs;
  try {
    design::validate(q);
    const auto a = design::analyse(q);
    *out = lab::to_proto(q, a);
    if (!a.report.stable) return invalid("design: the nominal loop of this tuning is unstable (closed-loop poles in Re >= 0)");
  } catch (const std::invalid_argument& e) {
    return invalid(std::string("design: ") + e.what());
  }
  return Status::OK;
}
}  // namespace

Status LabService::ValidateConfig(grpc::ServerContext* ctx, const v1::ValidateConfigRequest* req,
                                  v1::ValidateConfigResponse* resp) {
  Caller c;
  if (Status st = authenticate(ctx, Role::kViewer, c); !st.ok()) return st;
  if (Status st = check_request(*req); !st.ok()) return st;
  config::ServiceConfig cfg;
  std::optional<loop::RunSpec> experiment;
  if (Status st = config_from(req->source(), "source", cfg, experiment); !st.ok()) return st;
  if (Status st = design_of(cfg, resp->mutable_design()); !st.ok()) return st;
  *resp->mutable_effective() = lab::to_proto(cfg);
  if (experiment) *resp->mutable_experiment() = lab::to_proto(*experiment);
  return Status::OK;
}

Status LabService::ApplyConfig(grpc::ServerContext* ctx, const v1::ApplyConfigRequest* req,
                               v1::ApplyConfigResponse* resp) {
  return mutate(ctx, "ApplyConfig", Role::kAdmin, true, req->request_id(), resp, [&](const Caller&, Outcome& o) {
    if (Status st = check_request(*req); !st.ok()) return st;
    config::ServiceConfig cfg;
    std::optional<loop::RunSpec> experiment;
    if (Status st = config_from(req->source(), "source", cfg, experiment); !st.ok()) return st;
    if (Status st = design_of(cfg, resp->mutable_design()); !st.ok()) return st;
    msg::Command cmd = link_.make(msg::CMD_CONFIGURE);
    cmd.config(dds::to_msg(cfg));
    Status st = command(ctx, cmd, false, resp->mutable_result(), o);
    // An admin's call (this method's role): what it leaves unsafe is in the audit entry.
    std::string unsafe;
    for (const auto& u : config::unsafe_settings(cfg)) unsafe += (unsafe.empty() ? "" : "; ") + u;
    if (!unsafe.empty()) o.detail = "UNSAFE: " + unsafe + (o.detail.empty() ? "" : " | " + o.detail);
    resp->mutable_result()->set_request_id(req->request_id());
    if (st.ok()) *resp->mutable_applied() = lab::to_proto(cfg, resp->result().config_id());
    return st;
  });
}

// ---------------------------------------------------------------- design

Status LabService::AnalyzeDesign(grpc::ServerContext* ctx, const v1::AnalyzeDesignRequest* req, v1::DesignReport* resp) {
  Caller c;
  if (Status st = authenticate(ctx, Role::kViewer, c); !st.ok()) return st;
  if (Status st = check_request(*req); !st.ok()) return st;
  design::DesignQuery q;
  if (req->has_plant()) q.plant = {req->plant().b0(), req->plant().a1(), req->plant().a0()};
  const auto& d = req->design();
  if (d.has_fc()) q.fc_hz = d.fc();
  if (d.has_fm()) q.fm_hz = d.fm();
  if (d.has_fl()) q.fl_hz = d.fl();
  if (d.has_fs()) q.fs_hz = d.fs();
  if (req->has_gain_increase()) q.gain_increase = req->gain_increase();
  if (req->has_gain_decrease()) q.gain_decrease = req->gain_decrease();
  q.payload_change = req->payload_uncertainty();
  if (req->bode_points() > 10000)
    return invalid("bode_points = " + std::to_string(req->bode_points()) + " is out of range [0, 10000]");
  const double lo = req->has_bode_min_hz() ? req->bode_min_hz() : 0.1;
  const double hi = req->has_bode_max_hz() ? req->bode_max_hz() : q.fs_hz / 2.0;
  if (req->bode_points() > 0 && !(lo > 0.0 && lo < hi && hi <= 1e7))
    return invalid("bode_min_hz, bode_max_hz = " + std::to_string(lo) + ", " + std::to_string(hi) +
                   ": need 0 < min < max <= 1e7 Hz");
  try {
    design::validate(q);
  } catch (const std::invalid_argument& e) {
    return invalid(e.what());
  }
  auto done = heavy_.submit([&] {
    const auto a = design::analyse(q);
    *resp = lab::to_proto(q, a, static_cast<int>(req->bode_points()), lo, hi);
  });
  if (!done) return busy();
  try {
    done->get();
  } catch (const std::invalid_argument& e) {
    return invalid(e.what());
  }
  return Status::OK;
}

Status LabService::busy() const {
  return {StatusCode::RESOURCE_EXHAUSTED,
          "design queries: " + std::to_string(heavy_.workers()) + " running and " +
              std::to_string(heavy_.max_waiting()) +
              " waiting already (the most admitted: they run below the loop's priority); retry later"};
}

namespace {
struct Cancelled {};
}  // namespace

Status LabService::SearchDesignGrid(grpc::ServerContext* ctx, const v1::SearchDesignGridRequest* req,
                                    v1::SearchDesignGridResponse* resp) {
  Caller c;
  if (Status st = authenticate(ctx, Role::kViewer, c); !st.ok()) return st;
  if (Status st = check_request(*req); !st.ok()) return st;
  control::GridSpec g;
  if (req->has_fs()) g.fs = req->fs();
  auto axis = [](const v1::GridAxis& a) { return control::GridAxis{a.lo_hz(), a.hi_hz(), a.step_hz()}; };
  if (req->has_fm()) g.fm = axis(req->fm());
  if (req->has_fc()) g.fc = axis(req->fc());
  if (req->has_fl()) {
    g.fl = axis(req->fl());
    g.tie_fm_fl = false;
  }
  if (req->has_gain_increase()) g.uncertainty.gain_increase = req->gain_increase();
  if (req->has_gain_decrease()) g.uncertainty.gain_decrease = req->gain_decrease();
  try {
    control::validate(g);
  } catch (const std::invalid_argument& e) {
    return invalid(e.what());
  }
  const std::size_t n = g.fm.values().size() * g.fc.values().size() * (g.tie_fm_fl ? 1 : g.fl.values().size());
  if (n > 20000)
    return invalid("the grid has " + std::to_string(n) + " triples; at most 20000 per call (use coarser steps)");
  control::GridResult r;
  // On the heavy-work thread (lowest CPU priority, bounded queue), never on this one.
  auto done = heavy_.submit([&] {
    r = control::grid_search(g, [&](std::size_t, std::size_t) {
      if (ctx->IsCancelled() || stopping_.load()) throw Cancelled{};
    });
  });
  if (!done) return busy();
  try {
    done->get();
  } catch (const Cancelled&) {
    return {StatusCode::CANCELLED, "cancelled or past its deadline"};
  }
  resp->set_evaluated(r.evaluated);
  resp->set_feasible(r.feasible);
  resp->set_tied_fm_fl(g.tie_fm_fl);
  resp->set_criterion(std::string("feasible: eq. (10) and stability for both Table I cases; per (fm, fl") +
                      (g.tie_fm_fl ? " = fm" : "") +
                      ") the fc of lowest worst-case ||S||inf; choice: highest worst-case S bandwidth");
  auto put = [](const control::GridCandidate& c, v1::GridCandidate* o) {
    o->set_fm_hz(c.fm_hz);
    o->set_fl_hz(c.fl_hz);
    o->set_fc_hz(c.fc_hz);
    o->set_margin(c.margin);
    o->set_s_peak(c.s_peak);
    o->set_s_bandwidth_hz(c.s_bandwidth_hz);
  };
  for (const auto& p : r.per_pair) put(p, resp->add_feasible_per_pair());
  if (r.best) put(*r.best, resp->mutable_choice());
  return Status::OK;
}

// ---------------------------------------------------------------- runs

void LabService::fill_run(const RunRecord& r, v1::Run* out) const {
  const std::uint64_t id = r.info.run_id() != 0 ? r.info.run_id() : (r.summary ? r.summary->run_id() : 0);
  out->set_name(lab::run_name(id));
  out->set_run_id(id);
  out->set_active(r.info.active() && !r.summary);
  out->set_config_id(r.info.config().config_id());
  out->set_fs(r.info.config().design().fs_hz());
  try {
    if (!r.info.spec().reference().to_string().empty()) *out->mutable_spec() = lab::to_proto(dds::from_msg(r.info.spec()));
    if (!r.info.clock().to_string().empty()) out->set_clock(lab::to_proto(config::parse_clock(r.info.clock().to_string())));
  } catch (const std::exception&) {
  }
  if (r.summary) fill_summary(*r.summary, r.last_estimate, out->mutable_summary());
}

Status LabService::StartRun(grpc::ServerContext* ctx, const v1::StartRunRequest* req, v1::Run* resp) {
  return mutate(ctx, "StartRun", Role::kOperator, true, req->request_id(), resp, [&](const Caller&, Outcome& o) {
    if (Status st = check_request(*req); !st.ok()) return st;
    loop::RunSpec spec;
    try {
      spec = lab::from_proto(req->spec(), "spec");
    } catch (const std::invalid_argument& e) {
      return invalid(e.what());
    }
    const StageSnapshot snap = link_.snapshot();
    const auto cfg = in_force(snap);
    if (snap.loop_reachable && !cfg) return precondition("the loop is unconfigured: apply a configuration first");
    if (cfg) {
      try {
        config::validate_run(*cfg, spec);
      } catch (const std::invalid_argument& e) {
        return invalid(std::string("spec: ") + e.what());
      }
    }
    msg::Command cmd = link_.make(msg::CMD_START_RUN);
    cmd.spec(dds::to_msg(spec));
    v1::CommandResult result;
    Status st = command(ctx, cmd, false, &result, o);
    if (!st.ok()) return st;
    resp->set_name(lab::run_name(result.run_id()));
    resp->set_run_id(result.run_id());
    resp->set_active(true);
    *resp->mutable_spec() = lab::to_proto(spec);
    resp->set_clock(lab::to_proto(spec.clock ? *spec.clock : cfg ? cfg->loop.clock : config::LoopSettings::Clock::kLockstep));
    resp->set_config_id(result.config_id());
    msg::RunInfo info;
    info.run_id(result.run_id());
    info.active(true);
    info.spec(cmd.spec());
    info.clock(config::to_string(spec.clock ? *spec.clock : cfg ? cfg->loop.clock : config::LoopSettings::Clock::kLockstep));
    info.config().config_id(result.config_id());
    link_.note_started(info);
    o.detail = "started " + resp->name() + " (" + spec.name + ")";
    return Status::OK;
  });
}

Status LabService::StopRun(grpc::ServerContext* ctx, const v1::StopRunRequest* req, v1::Run* resp) {
  return mutate(ctx, "StopRun", Role::kOperator, true, req->request_id(), resp, [&](const Caller&, Outcome& o) {
    std::uint64_t id = 0;
    try {
      id = lab::parse_run_name(req->name(), "name");
    } catch (const std::invalid_argument& e) {
      return invalid(e.what());
    }
    const StageSnapshot snap = link_.snapshot();
    const bool active = snap.run && snap.run->info.active() && !snap.run->summary;
    if (id != 0 && (!active || snap.run->info.run_id() != id))
      return precondition(lab::run_name(id) + " is not the active run" +
                          (active ? " (" + lab::run_name(snap.run->info.run_id()) + " is)" : std::string(" (none is)")));
    v1::CommandResult result;
    Status st = command(ctx, link_.make(msg::CMD_STOP_RUN), false, &result, o);
    if (!st.ok()) return st;
    const std::uint64_t run = result.run_id();
    // The summary follows the reply: wait for it briefly, so that the answer has it.
    const auto until = Clock::now() + remaining(ctx, std::chrono::milliseconds(2000));
    std::optional<RunRecord> rec;
    while ((!(rec = link_.run(run)) || !rec->summary) && Clock::now() < until)
      std::this_thread::sleep_for(std::chrono::milliseconds(10));
    if (rec) fill_run(*rec, resp);
    else {
      resp->set_name(lab::run_name(run));
      resp->set_run_id(run);
    }
    resp->set_active(false);
    o.detail = "stopped " + lab::run_name(run);
    return Status::OK;
  });
}

Status LabService::node_command(grpc::ServerContext* ctx, const char* method, bool need_lease, msg::Command cmd,
                                 bool in_process_twin, const std::string& request_id, v1::CommandResult* resp,
                                 bool urgent) {
  return mutate(
      ctx, method, Role::kOperator, need_lease, request_id, resp,
      [&](const Caller&, Outcome& o) {
        Status st = command(ctx, cmd, in_process_twin, resp, o, urgent);
        resp->set_request_id(request_id);
        return st;
      },
      urgent);
}

Status LabService::Abort(grpc::ServerContext* ctx, const v1::AbortRequest* req, v1::CommandResult* resp) {
  // An emergency stop: any operator, lease or not, and never behind another call.
  return node_command(ctx, "Abort", false, link_.make(msg::CMD_ABORT, true), false, req->request_id(), resp, true);
}

Status LabService::ClearFault(grpc::ServerContext* ctx, const v1::ClearFaultRequest* req, v1::CommandResult* resp) {
  return node_command(ctx, "ClearFault", true, link_.make(msg::CMD_CLEAR_FAULT), false, req->request_id(), resp);
}

Status LabService::SetPayload(grpc::ServerContext* ctx, const v1::SetPayloadRequest* req, v1::CommandResult* resp) {
  const auto cfg = in_force(link_.snapshot());
  msg::Command cmd = link_.make(msg::CMD_SET_PAYLOAD);
  cmd.payload(req->payload());
  cmd.at_k(req->at_k());
  return node_command(ctx, "SetPayload", true, cmd, cfg && cfg->loop.daq == config::LoopSettings::Daq::kTwin,
                      req->request_id(), resp);
}

Status LabService::FreezeAdaptation(grpc::ServerContext* ctx, const v1::FreezeAdaptationRequest* req,
                                    v1::CommandResult* resp) {
  return node_command(ctx, "FreezeAdaptation", true, link_.make(msg::CMD_FREEZE_ADAPTATION), false, req->request_id(),
                      resp);
}

Status LabService::ResumeAdaptation(grpc::ServerContext* ctx, const v1::ResumeAdaptationRequest* req,
                                    v1::CommandResult* resp) {
  return node_command(ctx, "ResumeAdaptation", true, link_.make(msg::CMD_RESUME_ADAPTATION), false, req->request_id(),
                      resp);
}

Status LabService::ResetEstimator(grpc::ServerContext* ctx, const v1::ResetEstimatorRequest* req,
                                  v1::CommandResult* resp) {
  return node_command(ctx, "ResetEstimator", true, link_.make(msg::CMD_RESET_ESTIMATOR), false, req->request_id(),
                      resp);
}

Status LabService::GetRun(grpc::ServerContext* ctx, const v1::GetRunRequest* req, v1::Run* resp) {
  Caller c;
  if (Status st = authenticate(ctx, Role::kViewer, c); !st.ok()) return st;
  std::uint64_t id = 0;
  try {
    id = lab::parse_run_name(req->name(), "name");
  } catch (const std::invalid_argument& e) {
    return invalid(e.what());
  }
  std::optional<RunRecord> rec;
  if (id == 0) rec = link_.snapshot().run;
  else rec = link_.run(id);
  if (!rec) return {StatusCode::NOT_FOUND, (id ? lab::run_name(id) : std::string("runs/current")) +
                                               ": no such run known to this gateway (it keeps the last " +
                                               std::to_string(StageLink::kRunsKept) + ")"};
  fill_run(*rec, resp);
  return Status::OK;
}

Status LabService::ListRuns(grpc::ServerContext* ctx, const v1::ListRunsRequest* req, v1::ListRunsResponse* resp) {
  Caller c;
  if (Status st = authenticate(ctx, Role::kViewer, c); !st.ok()) return st;
  if (req->page_size() > 1000)
    return invalid("page_size = " + std::to_string(req->page_size()) + " is out of range [0, 1000] (0: 100)");
  const std::size_t size = req->page_size() == 0 ? 100 : req->page_size();
  std::uint64_t below = UINT64_MAX;
  if (!req->page_token().empty()) {
    try {
      std::size_t pos = 0;
      below = std::stoull(req->page_token(), &pos);
      if (pos != req->page_token().size()) throw std::invalid_argument("trailing");
    } catch (const std::exception&) {
      return invalid("page_token = '" + req->page_token().substr(0, 40) + "' is not a token this gateway gave");
    }
  }
  for (const auto& r : link_.runs()) {
    if (r.info.run_id() >= below || r.info.run_id() == 0) continue;
    if (static_cast<std::size_t>(resp->runs_size()) == size) {
      resp->set_next_page_token(std::to_string(resp->runs(resp->runs_size() - 1).run_id()));
      break;
    }
    fill_run(r, resp->add_runs());
  }
  return Status::OK;
}

// ---------------------------------------------------------------- live data

namespace {
// Ends a stream's subscription whichever way the handler returns.
template <typename Sub>
struct Unsubscribe {
  StageLink& link;
  std::shared_ptr<Sub> sub;
  ~Unsubscribe() { link.unsubscribe(sub); }
};
}  // namespace

template <typename Sub>
Status LabService::open_stream(const std::string& run_field, std::size_t capacity, std::shared_ptr<Sub>& sub) {
  std::uint64_t run = 0;
  try {
    run = lab::parse_run_name(run_field, "run");
  } catch (const std::invalid_argument& e) {
    return invalid(e.what());
  }
  if (run_field == "runs/current")  // the active or the last run ("": the active, else the next)
    if (const auto cur = link_.snapshot().run) run = cur->info.run_id();
  switch (link_.subscribe(run, capacity, sub)) {
    case StageLink::Open::kEnded:
      return precondition(lab::run_name(run) + " has ended and is no longer in the gateway's history (the last " +
                          std::to_string(StageLink::kHistoryBlocks / 200) + " s of the latest run): live streams only");
    case StageLink::Open::kUnknown:
      return {StatusCode::NOT_FOUND, lab::run_name(run) + ": no such run known to this gateway"};
    case StageLink::Open::kOk: break;
  }
  return Status::OK;
}

Status LabService::StreamSamples(grpc::ServerContext* ctx, const v1::StreamSamplesRequest* req,
                                 grpc::ServerWriter<v1::SampleBatch>* w) {
  Caller c;
  if (Status st = authenticate(ctx, Role::kViewer, c); !st.ok()) return st;
  const std::uint32_t dec = req->decimate() == 0 ? 1 : req->decimate();
  if (dec > 40000) return invalid("decimate = " + std::to_string(dec) + " is out of range [1, 40000] (0: 1)");
  const std::uint32_t cap = req->max_queue() == 0 ? 4096 : req->max_queue();
  if (cap > 65536) return invalid("max_queue = " + std::to_string(cap) + " is out of range [1, 65536] (0: 4096)");
  std::shared_ptr<SampleSubscription> sub;
  if (Status st = open_stream(req->run(), cap, sub); !st.ok()) return st;
  const Unsubscribe<SampleSubscription> unsub{link_, sub};

  std::uint64_t seq = 0;
  std::optional<std::uint64_t> last_block;
  v1::SampleBatch batch;
  bool pending = false;
  Clock::time_point pending_since{};
  auto flush = [&]() -> bool {
    if (!pending) return true;
    batch.set_seq(seq++);
    batch.set_stride(dec);
    pending = false;
    const bool ok = w->Write(batch);
    batch.Clear();
    return ok;
  };
  auto put_gap = [&](const Gap& g) {
    auto* o = batch.mutable_gap();
    o->set_items(o->items() + g.items);
    o->set_samples(o->samples() + g.samples);
    if (o->from_k() == 0 || g.from_k < o->from_k()) o->set_from_k(g.from_k);
    o->set_cause(o->cause().empty() ? g.cause : (o->cause() == g.cause ? o->cause() : o->cause() + "+" + g.cause));
    pending = true;
  };
  while (!ctx->IsCancelled() && !stopping_.load()) {
    auto e = sub->pop(pending ? std::chrono::milliseconds(5) : std::chrono::milliseconds(50));
    if (e) {
      const msg::SampleBlock& b = *e->item;
      Gap up;
      if (last_block) {
        const std::uint64_t expected = *last_block + 1 + e->gap.items;
        if (b.block_seq() > expected) {
          up.items = b.block_seq() - expected;
          up.samples = up.items * msg::kBlockSamples;
          up.from_k = b.first_k() - up.samples;
          up.cause = "upstream";
        }
      } else if (b.block_seq() > e->gap.items) {  // the run began before the gateway's history of it
        up.items = b.block_seq() - e->gap.items;
        up.samples = b.first_k();
        up.from_k = 0;
        up.cause = "history";
      }
      last_block = b.block_seq();
      // A gap must not merge with samples before it: flush first.
      if ((e->gap.any() || up.any()) && pending && !flush()) break;
      if (e->gap.any()) put_gap(e->gap);
      if (up.any()) put_gap(up);
      batch.set_run_id(b.run_id());
      const bool was_empty = batch.r_size() == 0;
      if (was_empty) batch.set_block_seq(b.block_seq());
      for (std::uint32_t i = 0; i < b.count(); ++i) {
        const std::uint64_t k = b.first_k() + i;
        if (k % dec != 0) continue;
        if (batch.r_size() == 0) batch.set_first_k(k);
        batch.add_r(b.r()[i]);
        batch.add_y_m(b.y_m()[i]);
        batch.add_y(b.y()[i]);
        batch.add_u(b.u()[i]);
      }
      if (was_empty && batch.r_size() > 0) pending_since = Clock::now();
      if (batch.r_size() > 0) pending = true;
      // A batch holds at least kBatchSamples or what came within kBatchAge: in real time
      // two or three 5 ms blocks per message, up to five when blocks come faster (lockstep,
      // a backlog) — fewer writes and TLS records than a message per block.
      if (pending && (batch.r_size() >= kBatchSamples || Clock::now() - pending_since > kBatchAge))
        if (!flush()) break;
      continue;
    }
    if (pending && Clock::now() - pending_since > kBatchAge && !flush()) break;
    if (pending) continue;
    std::uint64_t expected = 0;
    Clock::time_point at;
    if (sub->finished(expected, at)) {
      Gap trailing;
      const bool drained = sub->done(trailing);
      // Blocks accounted for: those received and those dropped after the last received.
      const std::uint64_t seen = (last_block ? *last_block + 1 : 0) + trailing.items;
      const bool all = seen >= expected;
      if (drained && (all || Clock::now() - at > std::chrono::milliseconds(1500))) {
        if (trailing.any()) put_gap(trailing);
        if (!all && expected > 0) {
          Gap tail;
          tail.items = expected - seen;
          tail.samples = tail.items * msg::kBlockSamples;
          tail.cause = "upstream";
          put_gap(tail);
        }
        batch.set_run_id(sub->run_id());
        batch.set_end_of_run(true);
        if (auto rec = link_.run(sub->run_id()); rec && rec->summary)
          fill_summary(*rec->summary, rec->last_estimate, batch.mutable_summary());
        pending = true;
        flush();
        return Status::OK;
      }
    }
  }
  if (stopping_.load()) return unavailable("the gateway is shutting down");
  return Status::OK;
}

Status LabService::StreamEstimates(grpc::ServerContext* ctx, const v1::StreamEstimatesRequest* req,
                                   grpc::ServerWriter<v1::EstimateEvent>* w) {
  Caller c;
  if (Status st = authenticate(ctx, Role::kViewer, c); !st.ok()) return st;
  const std::uint32_t cap = req->max_queue() == 0 ? 50000 : req->max_queue();
  if (cap > 1000000) return invalid("max_queue = " + std::to_string(cap) + " is out of range [1, 1000000] (0: 50000)");
  std::shared_ptr<EstimateSubscription> sub;
  if (Status st = open_stream(req->run(), cap, sub); !st.ok()) return st;
  const Unsubscribe<EstimateSubscription> unsub{link_, sub};
  std::uint64_t seq = 0;
  while (!ctx->IsCancelled() && !stopping_.load()) {
    auto e = sub->pop(std::chrono::milliseconds(50));
    if (e) {
      v1::EstimateEvent ev;
      ev.set_seq(seq++);
      if (e->gap.any()) {
        ev.mutable_gap()->set_items(e->gap.items);
        ev.mutable_gap()->set_samples(e->gap.samples);
        ev.mutable_gap()->set_from_k(e->gap.from_k);
        ev.mutable_gap()->set_cause(e->gap.cause);
      }
      if (const auto* x = std::get_if<msg::Estimates>(&e->item->v)) {
        ev.set_run_id(x->run_id());
        auto* o = ev.mutable_estimate();
        o->set_k(x->k());
        o->set_b0(x->b0());
        o->set_a1(x->a1());
        o->set_a0(x->a0());
        o->set_normalised_error(x->normalised_error());
        o->set_theta_sequence(x->theta_sequence());
        o->set_refusals(x->refusals());
        o->set_adapting(x->adapting());
      } else {
        const auto& t = std::get<msg::ControllerParams>(e->item->v);
        ev.set_run_id(t.run_id());
        auto* o = ev.mutable_theta();
        o->set_sequence(t.sequence_number());
        o->set_valid_from(t.valid_from());
        for (double v : t.theta1()) o->mutable_theta()->add_theta1(v);
        for (double v : t.theta2()) o->mutable_theta()->add_theta2(v);
        o->mutable_theta()->set_theta3(t.theta3());
        o->mutable_theta()->set_c0(t.c0());
        o->mutable_mapped_from()->set_b0(t.b0_hat());
        o->mutable_mapped_from()->set_a1(t.a1_hat());
        o->mutable_mapped_from()->set_a0(t.a0_hat());
      }
      if (!w->Write(ev)) break;
      continue;
    }
    std::uint64_t expected = 0;
    Clock::time_point at;
    Gap trailing;
    if (sub->finished(expected, at) && sub->done(trailing) && Clock::now() - at > std::chrono::milliseconds(500)) {
      v1::EstimateEvent ev;
      ev.set_seq(seq++);
      ev.set_run_id(sub->run_id());
      ev.set_end_of_run(true);
      if (trailing.any()) {
        ev.mutable_gap()->set_items(trailing.items);
        ev.mutable_gap()->set_cause(trailing.cause);
      }
      w->Write(ev);
      return Status::OK;
    }
  }
  if (stopping_.load()) return unavailable("the gateway is shutting down");
  return Status::OK;
}

// ---------------------------------------------------------------- recordings

namespace {

constexpr std::chrono::seconds kWrittenRecently{5};  // no summary and modified since: being written
constexpr std::chrono::seconds kRecorderFresh{3};    // a recorder status this young names the open file
const char* const kNoDirectory =
    "the gateway has no --recordings directory (start it with --recordings DIR, the directory mrac-recorder "
    "writes into)";

std::string base_name(const std::string& p) {
  const auto slash = p.rfind('/');
  return slash == std::string::npos ? p : p.substr(slash + 1);
}

std::int64_t unix_ns_now() {
  return std::chrono::duration_cast<std::chrono::nanoseconds>(std::chrono::system_clock::now().time_since_epoch())
      .count();
}

// The recorder's reason without its own "refused: " (the status says that) and directories.
std::string recorder_reason(const msg::CommandReply& r) {
  std::string s = strip_directories(r.reason().to_string());
  if (s.rfind("refused: ", 0) == 0) s.erase(0, 9);
  return s;
}

// Closes a file descriptor whichever way the handler returns.
struct Fd {
  int fd = -1;
  ~Fd() {
    if (fd >= 0) ::close(fd);
  }
};

}  // namespace

std::string LabService::current_recording() const {
  const auto r = link_.recorder();
  if (!r || Clock::now() - r->seen > kRecorderFresh || r->status.open_files() == 0) return "";
  return base_name(r->status.file().to_string());
}

void LabService::fill_recording(const RecordingInfo& r, const std::string& current, v1::Recording* out) const {
  if (!r.file.file_name.empty()) out->set_name(recording_name(r.file.file_name));
  out->set_file_name(r.file.file_name);
  out->set_size_bytes(r.file.size);
  out->set_complete(r.complete);
  const bool recent = unix_ns_now() - r.file.mtime_ns <
                      std::chrono::duration_cast<std::chrono::nanoseconds>(kWrittenRecently).count();
  // A file with its summary is closed, whatever an older recorder status still says.
  out->set_recording(!r.complete && ((!current.empty() && current == r.file.file_name) || recent));
  out->set_run_id(r.run_id);
  out->set_mode(r.mode);
  out->set_label(r.label);
  out->set_message_count(r.message_count);
  out->set_start_unix_ns(r.start_ns);
  out->set_end_unix_ns(r.end_ns);
  out->set_end(r.end);
  out->set_rmse_um(r.rmse_um);
  out->set_started_utc(r.started_utc);
  out->set_modified_unix_ns(r.file.mtime_ns);
  out->set_problem(r.problem);
}

Status LabService::recorder_command(grpc::ServerContext* ctx, msg::Command c, msg::CommandReply& reply, Outcome& o) {
  const auto timeout = remaining(ctx, limits_.command_timeout);
  if (timeout.count() <= 0) return {StatusCode::DEADLINE_EXCEEDED, "the deadline passed before the command was sent"};
  const auto r = link_.call(c, "mrac-recorder", timeout);
  if (!r)
    return unavailable("no mrac-recorder answered within " + std::to_string(timeout.count()) +
                       " ms: is it running, on this DDS domain?");
  reply = *r;
  o.run_id = r->run_id();
  o.detail = "mrac-recorder: " + strip_directories(r->reason().to_string());
  if (!r->accepted()) return precondition("mrac-recorder refused: " + recorder_reason(*r));
  return Status::OK;
}

Status LabService::find_recording(const std::string& name, RecordingFile& out) const {
  std::string file;
  try {
    file = parse_recording_name(name, "name");
  } catch (const std::invalid_argument& e) {
    return invalid(e.what());
  }
  if (!recordings_.configured()) return precondition(kNoDirectory);
  const auto f = recordings_.stat(file);
  if (!f) return {StatusCode::NOT_FOUND, name + ": no such recording in the gateway's recordings directory"};
  out = *f;
  return Status::OK;
}

Status LabService::StartRecording(grpc::ServerContext* ctx, const v1::StartRecordingRequest* req, v1::Recording* resp) {
  return mutate(ctx, "StartRecording", Role::kOperator, true, req->request_id(), resp, [&](const Caller&, Outcome& o) {
    if (Status st = check_request(*req); !st.ok()) return st;
    std::string label;
    try {
      label = check_recording_label(req->label(), "label", "manual");
    } catch (const std::invalid_argument& e) {
      return invalid(e.what());
    }
    msg::Command cmd = link_.make(msg::CMD_RECORD_START);
    cmd.label(label);
    msg::CommandReply reply;
    if (Status st = recorder_command(ctx, cmd, reply, o); !st.ok()) return st;
    const auto files = mcap_file_names(reply.reason().to_string());
    RecordingInfo info;
    if (!files.empty()) {
      info.file.file_name = files.front();
      if (recordings_.configured())
        if (const auto f = recordings_.stat(files.front())) info = recordings_.describe(*f);
    }
    if (info.mode.empty()) info.mode = "manual";
    if (info.label.empty()) info.label = label;
    fill_recording(info, info.file.file_name, resp);
    resp->set_recording(true);
    resp->set_complete(false);
    o.detail = "recording '" + label + "' into " + (files.empty() ? std::string("?") : files.front());
    return Status::OK;
  });
}

Status LabService::StopRecording(grpc::ServerContext* ctx, const v1::StopRecordingRequest* req,
                                 v1::StopRecordingResponse* resp) {
  return mutate(ctx, "StopRecording", Role::kOperator, true, req->request_id(), resp, [&](const Caller&, Outcome& o) {
    if (Status st = check_request(*req); !st.ok()) return st;
    std::string label;
    try {
      label = check_recording_label(req->label(), "label", "");
    } catch (const std::invalid_argument& e) {
      return invalid(e.what());
    }
    msg::Command cmd = link_.make(msg::CMD_RECORD_STOP);
    cmd.label(label);
    msg::CommandReply reply;
    Status st = recorder_command(ctx, cmd, reply, o);
    resp->set_request_id(req->request_id());
    if (!st.ok()) return st;
    resp->set_reason(recorder_reason(reply));
    for (const auto& f : mcap_file_names(reply.reason().to_string())) resp->add_names(recording_name(f));
    return Status::OK;
  });
}

Status LabService::ListRecordings(grpc::ServerContext* ctx, const v1::ListRecordingsRequest* req,
                                  v1::ListRecordingsResponse* resp) {
  Caller c;
  if (Status st = authenticate(ctx, Role::kViewer, c); !st.ok()) return st;
  if (req->page_size() > 1000)
    return invalid("page_size = " + std::to_string(req->page_size()) + " is out of range [0, 1000] (0: 100)");
  const std::size_t size = req->page_size() == 0 ? 100 : req->page_size();
  std::size_t offset = 0;
  if (!req->page_token().empty()) {
    try {
      std::size_t pos = 0;
      offset = std::stoull(req->page_token(), &pos);
      if (pos != req->page_token().size() || req->page_token()[0] == '-') throw std::invalid_argument("trailing");
    } catch (const std::exception&) {
      return invalid("page_token = '" + req->page_token().substr(0, 40) + "' is not a token this gateway gave");
    }
  }
  if (!recordings_.configured()) return precondition(kNoDirectory);
  std::vector<RecordingFile> files;
  try {
    files = recordings_.list();
  } catch (const std::exception& e) {
    return precondition(strip_directories(e.what()));
  }
  resp->set_total(files.size());
  const std::string current = current_recording();
  const std::size_t end = offset >= files.size() ? offset : std::min(files.size(), offset + size);
  for (std::size_t i = offset; i < end; ++i) {
    if (ctx->IsCancelled()) return {StatusCode::CANCELLED, "cancelled"};
    fill_recording(recordings_.describe(files[i]), current, resp->add_recordings());
  }
  if (end < files.size()) resp->set_next_page_token(std::to_string(end));
  return Status::OK;
}

Status LabService::GetRecording(grpc::ServerContext* ctx, const v1::GetRecordingRequest* req, v1::Recording* resp) {
  Caller c;
  if (Status st = authenticate(ctx, Role::kViewer, c); !st.ok()) return st;
  RecordingFile f;
  if (Status st = find_recording(req->name(), f); !st.ok()) return st;
  fill_recording(recordings_.describe(f), current_recording(), resp);
  return Status::OK;
}

Status LabService::DownloadRecording(grpc::ServerContext* ctx, const v1::DownloadRecordingRequest* req,
                                     grpc::ServerWriter<v1::RecordingChunk>* w) {
  Caller c;
  if (Status st = authenticate(ctx, Role::kViewer, c); !st.ok()) return st;
  RecordingFile f;
  if (Status st = find_recording(req->name(), f); !st.ok()) return st;
  Fd fd{::open(recordings_.path_of(f.file_name).c_str(), O_RDONLY | O_CLOEXEC | O_NOFOLLOW)};
  struct stat st {};
  if (fd.fd < 0 || ::fstat(fd.fd, &st) != 0 || !S_ISREG(st.st_mode)) {
    const int e = errno;
    if (fd.fd < 0 && e != ENOENT && e != ELOOP)
      return precondition(req->name() + ": cannot read the file: " + std::strerror(e));
    return {StatusCode::NOT_FOUND, req->name() + ": no such recording in the gateway's recordings directory"};
  }
  // A file still being written: what it holds now (its size when the download started).
  const auto total = static_cast<std::uint64_t>(st.st_size);
  if (req->offset() > total)
    return {StatusCode::OUT_OF_RANGE, "offset = " + std::to_string(req->offset()) + " is beyond the end of " +
                                          req->name() + " (" + std::to_string(total) + " bytes)"};
  std::uint64_t pos = req->offset();
  do {
    if (ctx->IsCancelled()) return {StatusCode::CANCELLED, "cancelled"};
    if (stopping_.load()) return unavailable("the gateway is shutting down");
    const auto n = static_cast<std::size_t>(std::min<std::uint64_t>(limits_.download_chunk_bytes, total - pos));
    v1::RecordingChunk chunk;
    std::string* data = chunk.mutable_data();
    data->resize(n);
    for (std::size_t got = 0; got < n;) {
      const ssize_t r = ::pread(fd.fd, data->data() + got, n - got, static_cast<off_t>(pos + got));
      if (r < 0 && errno == EINTR) continue;
      if (r < 0) return {StatusCode::INTERNAL, req->name() + ": read failed at offset " + std::to_string(pos + got) +
                                                   ": " + std::strerror(errno)};
      if (r == 0)
        return {StatusCode::ABORTED, req->name() + " shrank to " + std::to_string(pos + got) +
                                         " bytes while being downloaded"};
      got += static_cast<std::size_t>(r);
    }
    chunk.set_offset(pos);
    chunk.set_total_size(total);
    pos += n;
    chunk.set_last(pos == total);
    if (!w->Write(chunk)) return {StatusCode::CANCELLED, "the client went away"};
  } while (pos < total);
  return Status::OK;
}

Status LabService::GetRecorderStatus(grpc::ServerContext* ctx, const v1::GetRecorderStatusRequest*,
                                     v1::RecorderStatus* resp) {
  Caller c;
  if (Status st = authenticate(ctx, Role::kViewer, c); !st.ok()) return st;
  const auto r = link_.recorder();
  if (!r)
    return unavailable("no status from mrac-recorder (nanomrac/recorder/status) seen: is it running, on this DDS domain?");
  const msg::RecorderStatus& s = r->status;
  const double age = std::chrono::duration<double>(Clock::now() - r->seen).count();
  if (Clock::now() - r->seen > kRecorderFresh && s.state() != msg::STATE_FINALIZED) {
    // It publishes every 500 ms: silent this long, it is gone (killed, cut off), whatever it last
    // said. A recorder that said goodbye (finalized) stopped cleanly and is reported as such.
    resp->set_state(v1::NODE_STATE_UNSPECIFIED);
    resp->set_reason("no status from mrac-recorder for " + std::to_string(static_cast<int>(age)) +
                     " s: killed or cut off (its last: " + dds::to_string(s.state()) + ", " +
                     strip_directories(s.reason().to_string()) + ")");
  } else {
    resp->set_state(to_proto(s.state()));
    resp->set_reason(strip_directories(s.reason().to_string()));
  }
  resp->set_directory(base_name(s.directory().to_string()));  // not the server's path
  if (!s.file().to_string().empty()) resp->set_file(recording_name(base_name(s.file().to_string())));
  resp->set_run_id(s.run_id());
  resp->set_open_files(s.open_files());
  resp->set_files_closed(s.files_closed());
  resp->set_received(s.received());
  resp->set_written(s.written());
  resp->set_lost(s.lost());
  resp->set_bytes(s.bytes());
  resp->set_error(strip_directories(s.error().to_string()));
  resp->set_age_s(std::chrono::duration<double>(Clock::now() - r->seen).count());
  return Status::OK;
}

// ---------------------------------------------------------------- lease

Status LabService::AcquireLease(grpc::ServerContext* ctx, const v1::AcquireLeaseRequest* req, v1::Lease* resp) {
  return mutate(ctx, "AcquireLease", Role::kOperator, false, "", resp, [&](const Caller& c, Outcome& o) {
    if (Status st = check_request(*req); !st.ok()) return st;
    if (auto e = LeaseManager::ttl_error(req->ttl_s()); !e.empty()) return invalid(e);
    const auto r = lease_.acquire(c.who.name, req->ttl_s());
    fill_lease(r.lease, resp);
    if (!r.ok) return precondition(r.error);
    o.detail = "lease held by " + c.who.name + " for " + std::to_string(r.lease.expires_in_s) + " s";
    return Status::OK;
  });
}

Status LabService::RenewLease(grpc::ServerContext* ctx, const v1::RenewLeaseRequest* req, v1::Lease* resp) {
  return mutate(ctx, "RenewLease", Role::kOperator, false, "", resp, [&](const Caller& c, Outcome& o) {
    if (Status st = check_request(*req); !st.ok()) return st;
    if (auto e = LeaseManager::ttl_error(req->ttl_s()); !e.empty()) return invalid(e);
    const auto r = lease_.renew(c.who.name, req->lease_id(), req->ttl_s());
    fill_lease(r.lease, resp);
    if (!r.ok) return precondition(r.error);
    o.detail = "renewed";
    return Status::OK;
  });
}

Status LabService::ReleaseLease(grpc::ServerContext* ctx, const v1::ReleaseLeaseRequest* req, v1::Lease* resp) {
  return mutate(ctx, "ReleaseLease", Role::kOperator, false, "", resp, [&](const Caller& c, Outcome& o) {
    const auto r = lease_.release(c.who.name, req->lease_id());
    fill_lease(r.lease, resp);
    if (!r.ok) return precondition(r.error);
    o.detail = "released";
    return Status::OK;
  });
}

Status LabService::BreakLease(grpc::ServerContext* ctx, const v1::BreakLeaseRequest* req, v1::Lease* resp) {
  return mutate(ctx, "BreakLease", Role::kAdmin, false, "", resp, [&](const Caller&, Outcome& o) {
    const auto r = lease_.break_lease();
    fill_lease(r.lease, resp);
    resp->set_lease_id("");
    o.detail = r.lease.held ? "broke the lease of " + r.lease.holder + " (" + req->reason().substr(0, 120) + ")"
                            : "no lease was held";
    return Status::OK;
  });
}

Status LabService::GetLease(grpc::ServerContext* ctx, const v1::GetLeaseRequest*, v1::Lease* resp) {
  Caller c;
  if (Status st = authenticate(ctx, Role::kViewer, c); !st.ok()) return st;
  fill_lease(lease_.view(c.who.name), resp);
  return Status::OK;
}

}  // namespace nanomrac::gateway
