// LabService: runs (start, stop, abort and the node commands, listing) and their live data
// (StreamSamples, StreamEstimates).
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

}  // namespace nanomrac::gateway
