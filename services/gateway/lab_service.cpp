// The LabService (lab_service.hpp): authentication, audit, the mutations' one path, status and
// the lease. Configuration and design, runs and live data, recordings: lab_service_*.cpp.
#include "lab_service.hpp"


#include <algorithm>
#include <cerrno>
#include <cmath>
#include <cstring>
#include <thread>

#include <spdlog/spdlog.h>

#include "dds/convert.hpp"
#include "lab/convert.hpp"
#include "lab_service_internal.hpp"

namespace nanomrac::gateway {

using grpc::Status;
using grpc::StatusCode;
using Clock = std::chrono::steady_clock;
using namespace internal;  // NOLINT: the gateway's own helpers

namespace {
msg::Role to_msg(Role r) noexcept {
  switch (r) {
    case Role::kViewer: return msg::ROLE_VIEWER;
    case Role::kOperator: return msg::ROLE_OPERATOR;
    case Role::kAdmin: return msg::ROLE_ADMIN;
  }
  return msg::ROLE_NONE;
}
}  // namespace

LabService::LabService(StageLink& link, TokenStore tokens, ServiceLimits limits, std::string recordings_dir,
                       std::string state_dir)
    : link_(link),
      tokens_(std::move(tokens)),
      guard_(limits.auth),
      limits_(limits),
      recordings_(std::move(recordings_dir)),
      book_(std::move(state_dir)),
      heavy_(limits.design_workers, limits.design_waiting) {
  spdlog::info("mrac-gateway: design queries on {} thread(s) at {}, at most {} waiting", heavy_.workers(),
               heavy_.priority(), heavy_.max_waiting());
  if (!book_.persistent())
    spdlog::warn("mrac-gateway: no --state-dir: presets and run notes are kept in memory only (lost at exit)");
  // A link without a poller of its own is polled here, on the streams' thread.
  if (!link_.own_poller()) pump_.every(StageLink::kPollEvery, [this] { link_.poll_once(); });
  pump_.every(kBookSync, [this] { sync_book(); });
}

// ---------------------------------------------------------------- common

Status LabService::authenticate(grpc::ServerContextBase* ctx, Role need, Caller& out, const char* method,
                                const std::string& request_id) const {
  Status st = check_token(ctx, need, out);
  if (st.ok()) return st;
  return refused(out, st, method, request_id);
}

Status LabService::refused(Caller& out, Status st, const char* method, const std::string& request_id) const {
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

Status LabService::check_token(grpc::ServerContextBase* ctx, Role need, Caller& out) const {
  const auto& md = ctx->client_metadata();
  std::string peer = ctx->peer();
  // The web panel's in-process calls name the browser's address (never a remote caller's claim).
  if (peer.rfind("inproc", 0) == 0)
    if (const auto w = md.find(kWebPeerKey); w != md.end()) peer = "web:" + std::string(w->second.data(), w->second.size());
  const auto it = md.find("authorization");
  return check_header(peer, md.count("authorization"),
                      it == md.end() ? std::string_view() : std::string_view(it->second.data(), it->second.size()), need,
                      out);
}

Status LabService::check_header(const std::string& peer, std::size_t headers, std::string_view header, Role need,
                                Caller& out) const {
  out.peer = peer.substr(0, 64);
  if (const double s = guard_.locked_for(peer_host(out.peer)); s > 0) {
    out.locked_out = true;
    return {StatusCode::UNAUTHENTICATED, "locked out for " + std::to_string(static_cast<int>(s) + 1) +
                                             " s more: too many failed authentications from " + peer_host(out.peer)};
  }
  if (headers == 0) return {StatusCode::UNAUTHENTICATED, "no token: send 'authorization: Bearer <token>' metadata"};
  if (headers != 1) return {StatusCode::UNAUTHENTICATED, "more than one authorization header"};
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

Status LabService::web_login(std::string_view token, const std::string& peer, Identity& who) const {
  Caller c;
  const std::string header = "Bearer " + std::string(token);
  Status st = check_header(peer, 1, header, Role::kViewer, c);
  if (!st.ok()) return refused(c, st, "WebLogin", "");
  who = c.who;
  audit(c, "WebLogin", "", st, Outcome{"a web panel session"}, false);
  return st;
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
  e.role(c.who.name.empty() ? msg::ROLE_NONE : to_msg(c.who.role));
  e.peer(c.peer.substr(0, 64));
  e.method(std::string(method).substr(0, 32));
  e.request_id(request_id.substr(0, 128));
  e.code(code_name(st.error_code()));
  e.detail(detail.substr(0, 256));
  e.run_id(o.run_id);
  e.config_id(o.config_id);
  if (to_dds) link_.audit(e);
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
    const double fs = snap.config ? snap.config->design().fs() : control::kFsHz;
    s->set_run_time_s(fs > 0 ? static_cast<double>(l.k()) / fs : 0.0);
    auto* c = s->mutable_counters();
    c->set_k(l.k());
    c->set_overruns(l.overruns());
    c->set_missed_fraction(missed_fraction(l.k(), l.overruns()));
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
    s->set_plant_matched(l.plant_matched());
    s->set_estimator_matched(l.estimator_matched());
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

grpc::ServerWriteReactor<v1::StageStatus>* LabService::WatchStatus(grpc::CallbackServerContext* ctx,
                                                                   const v1::WatchStatusRequest* req) {
  using Refused = RefusedWriter<v1::StageStatus>;
  Caller c;
  if (Status st = authenticate(ctx, Role::kViewer, c); !st.ok()) return new Refused(st);
  const std::uint32_t period = req->period_ms() == 0 ? 500 : req->period_ms();
  if (period < 50 || period > 60000)
    return new Refused(
        invalid("period_ms = " + std::to_string(req->period_ms()) + " is out of range [50, 60000] (0: 500)"));
  // A status at once, then at the period or as soon as the state changes (the pump asks
  // every few ms; a changed link version is a change).
  struct Watch {
    std::uint64_t seen = 0;
    std::chrono::steady_clock::time_point next{};
    bool first = true;
  };
  auto watch = std::make_shared<Watch>();
  return pumped<v1::StageStatus>(
      [this, watch, who = c.who.name, every = std::chrono::milliseconds(period)](v1::StageStatus& out, Status& end) {
        if (stopping_.load()) {
          end = Status::OK;  // as before: a watch ends cleanly at shutdown
          return Step::kEnd;
        }
        const auto now = std::chrono::steady_clock::now();
        const std::uint64_t v = link_.version();
        if (!watch->first && v == watch->seen && now < watch->next) return Step::kNone;
        watch->first = false;
        watch->seen = v;
        watch->next = now + every;
        fill_status(&out, who);
        return Step::kWrite;
      });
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
