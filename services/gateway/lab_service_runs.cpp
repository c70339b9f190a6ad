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
#include "config/enums.hpp"
#include "ident/fit.hpp"
#include "sim/scan.hpp"

namespace nanomrac::gateway {

using grpc::Status;
using grpc::StatusCode;
using Clock = std::chrono::steady_clock;
using namespace internal;  // NOLINT: the gateway's own helpers

// ---------------------------------------------------------------- runs

void LabService::fill_run(const RunRecord& r, v1::Run* out) const {
  fill_link(r, out);
  book_.decorate(*out);
  if (out->ended_unix_ms() == 0) out->set_ended_unix_ms(r.ended_unix_ms);  // not in the book yet
}

void LabService::fill_run(const RunRecord& r, const v1::Run* kept, v1::Run* out) {
  fill_link(r, out);
  RunBook::decorate_with(kept, *out);
  if (out->ended_unix_ms() == 0) out->set_ended_unix_ms(r.ended_unix_ms);  // not in the book yet
}

void LabService::fill_link(const RunRecord& r, v1::Run* out) {
  const std::uint64_t id = r.info.run_id() != 0 ? r.info.run_id() : (r.summary ? r.summary->run_id() : 0);
  out->set_name(lab::run_name(id));
  out->set_run_id(id);
  out->set_active(r.info.active() && !r.summary);
  out->set_config_id(r.info.config().config_id());
  out->set_fs(r.info.config().design().fs());
  try {
    if (r.info.spec().reference() != msg::REFERENCE_UNSPECIFIED) *out->mutable_spec() = lab::to_proto(dds::from_msg(r.info.spec()));
    if (r.info.clock() != msg::CLOCK_MODE_UNSPECIFIED) out->set_clock(lab::to_proto(dds::from_msg(r.info.clock(), "clock")));
  } catch (const std::exception&) {
  }
  if (r.summary) fill_summary(*r.summary, r.last_estimate, out->mutable_summary());
}

Status LabService::StartRun(grpc::ServerContext* ctx, const v1::StartRunRequest* req, v1::Run* resp) {
  return mutate(ctx, "StartRun", Role::kOperator, true, req->request_id(), resp, [&](const Caller& caller, Outcome& o) {
    if (Status st = check_request(*req); !st.ok()) return st;
    // From a preset: its spec with the request's set fields over it; its sample and tags the
    // run's unless the request gives its own (tags: both).
    v1::RunSpec given = req->spec();
    v1::RunNotes notes = req->notes();
    v1::Preset preset;
    if (!req->preset().empty()) {
      try {
        preset = book_.preset(req->preset());
      } catch (const BookError& e) {
        if (e.kind != BookError::Kind::kNotFound) return book_status(e);
        return Status(StatusCode::NOT_FOUND, std::string("preset = '") + req->preset() + "': " + e.what() +
                                           "; the built-in presets (spec.preset): payload-step, stationary-1, "
                                           "stationary-2, stationary-3");
      }
      given = preset.spec();
      given.MergeFrom(req->spec());
      if (notes.sample().empty()) notes.set_sample(preset.notes().sample());
      for (const auto& t : preset.notes().tags()) notes.add_tags(t);
    }
    try {
      notes = checked_notes(notes, "notes");
    } catch (const BookError& e) {
      return book_status(e);
    }
    loop::RunSpec spec;
    try {
      spec = lab::from_proto(given, "spec");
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
        return invalid(std::string("spec: ") + e.what() +
                       (preset.version() ? " (from " + preset.name() + " version " + std::to_string(preset.version()) + ")" : ""));
      }
    }
    msg::Command cmd = link_.make(msg::CMD_START_RUN);
    cmd.spec(dds::to_msg(spec));
    v1::CommandResult result;
    Status st = command(ctx, cmd, false, &result, o);
    if (!st.ok()) return st;
    // The run's context, before anything else reads the run (the recorder gets it on DDS).
    try {
      publish_notes(book_.note_start(result.run_id(), preset.name(), preset.version(), notes, caller.who.name,
                                     std::chrono::duration_cast<std::chrono::milliseconds>(
                                         std::chrono::system_clock::now().time_since_epoch())
                                         .count()));
    } catch (const BookError& e) {
      spdlog::error("mrac-gateway: {} started, its notes not kept: {}", lab::run_name(result.run_id()), e.what());
      o.detail = std::string("notes not kept: ") + e.what() + "; ";
    }
    resp->set_name(lab::run_name(result.run_id()));
    resp->set_run_id(result.run_id());
    resp->set_active(true);
    *resp->mutable_spec() = lab::to_proto(spec);
    resp->set_clock(lab::to_proto(spec.clock ? *spec.clock : cfg ? cfg->loop.clock : config::LoopSettings::Clock::kLockstep));
    resp->set_config_id(result.config_id());
    book_.decorate(*resp);
    msg::RunInfo info;
    info.run_id(result.run_id());
    info.active(true);
    info.spec(cmd.spec());
    info.clock(dds::to_msg(spec.clock ? *spec.clock : cfg ? cfg->loop.clock : config::LoopSettings::Clock::kLockstep));
    // The configuration the run starts on, when it is the one the gateway knows (its stage's
    // axes name what the run's streams may ask for); else its id alone, until the loop's RunInfo.
    if (snap.config && snap.config->config_id() == result.config_id()) info.config(*snap.config);
    info.config().config_id(result.config_id());
    link_.note_started(info);
    o.detail += "started " + resp->name() + " (" + spec.name + (preset.version() ? ", " + preset.name() + " version " + std::to_string(preset.version()) : std::string()) + ")";
    return Status::OK;
  });
}

Status LabService::UploadWaveform(grpc::ServerContext* ctx, const v1::UploadWaveformRequest* req, v1::Waveform* resp) {
  return mutate(ctx, "UploadWaveform", Role::kOperator, true, req->request_id(), resp, [&](const Caller&, Outcome& o) {
    const auto n = static_cast<std::size_t>(req->points_um_size());
    if (n < 1 || n > scan::kMaxTablePoints)
      return invalid("points_um: " + std::to_string(n) + " points, out of range [1, " + std::to_string(scan::kMaxTablePoints) + "]");
    std::vector<double> points(req->points_um().begin(), req->points_um().end());
    for (std::size_t i = 0; i < n; ++i)
      if (!std::isfinite(points[i]))
        return invalid("points_um[" + std::to_string(i) + "] = " + control::format_number(points[i]) + " is not a finite number");
    const std::uint64_t id = scan::table_id(points);
    auto m = std::make_unique<msg::Waveform>();  // 2 MB: not on a stack
    m->id(id);
    m->points(static_cast<std::uint32_t>(n));
    std::copy(points.begin(), points.end(), m->points_um().begin());
    // Answered once the services have it: a table run started next finds it everywhere.
    if (!link_.publish_waveform(*m, remaining(ctx, std::chrono::milliseconds(10000))))
      return unavailable("waveforms/" + std::to_string(id) + ": not acknowledged by every service in time (is the stage up?)");
    const auto [lo, hi] = std::minmax_element(points.begin(), points.end());
    resp->set_name("waveforms/" + std::to_string(id));
    resp->set_id(id);
    resp->set_points(static_cast<std::uint32_t>(n));
    resp->set_min_um(*lo);
    resp->set_max_um(*hi);
    o.detail = "uploaded " + resp->name() + " (" + std::to_string(n) + " points)";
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

// ---------------------------------------------------------------- live data

template <typename Sub>
Status LabService::open_stream(const std::string& run_field, std::size_t capacity, std::uint32_t axis,
                               std::shared_ptr<Sub>& sub) {
  std::uint64_t run = 0;
  try {
    run = lab::parse_run_name(run_field, "run");
  } catch (const std::invalid_argument& e) {
    return invalid(e.what());
  }
  if (axis >= StageLink::kMaxAxes)
    return invalid("axis = " + std::to_string(axis) + " is out of range [0, " + std::to_string(StageLink::kMaxAxes - 1) +
                   "] (0 x, 1 y, 2 z)");
  if (lab::names_latest_run(run_field))  // the active or the last run ("": the active, else the next)
    if (const auto cur = link_.snapshot().run) run = cur->info.run_id();
  // A run known to have fewer axes is refused (the next run's axes, or a run's whose configuration
  // the gateway has not seen, are not known yet: a stream of
  // an axis it lacks ends with its end, empty).
  if (run != 0)
    if (const auto rec = link_.run(run);
        rec && rec->info.spec().reference() != msg::REFERENCE_UNSPECIFIED && rec->info.config().stage().axes() != 0) {
      const int axes = dds::from_msg(rec->info.spec()).axes(static_cast<int>(rec->info.config().stage().axes()));
      if (static_cast<int>(axis) >= axes)
        return invalid("axis = " + std::to_string(axis) + ": " + lab::run_name(run) + " drives " + std::to_string(axes) +
                       (axes == 1 ? " axis (0, x)" : axes == 2 ? " axes (0 x, 1 y)" : " axes (0 x, 1 y, 2 z)"));
    }
  switch (link_.subscribe(run, capacity, axis, sub)) {
    case StageLink::Open::kEnded:
      return precondition(lab::run_name(run) + " has ended and is no longer in the gateway's history (the last " +
                          std::to_string(StageLink::kHistoryBlocks / 200) + " s of the latest run): live streams only");
    case StageLink::Open::kUnknown:
      return {StatusCode::NOT_FOUND, lab::run_name(run) + ": no such run known to this gateway"};
    case StageLink::Open::kOk: break;
  }
  return Status::OK;
}

namespace {
// A live sample stream between two messages: the pump asks for the next one (stream_pump.hpp);
// what is ready is batched, nothing waits. Ends its subscription when the stream is gone.
class SampleStream {
 public:
  SampleStream(StageLink& link, std::shared_ptr<SampleSubscription> sub, std::uint32_t dec,
               const std::atomic<bool>& stopping)
      : link_(link), sub_(std::move(sub)), dec_(dec), stopping_(stopping) {}
  ~SampleStream() { link_.unsubscribe(sub_); }
  SampleStream(const SampleStream&) = delete;
  SampleStream& operator=(const SampleStream&) = delete;

  Step next(v1::SampleBatch& out, Status& end) {
    if (stopping_.load()) {
      end = unavailable("the gateway is shutting down");
      return Step::kEnd;
    }
    for (;;) {
      std::optional<SampleSubscription::Entry> e = std::move(held_);
      held_.reset();
      if (!e) e = sub_->pop(std::chrono::milliseconds(0));
      if (e) {
        const msg::SampleBlock& b = *e->item;
        const Gap up = upstream(b, e->gap);
        // A gap must not merge with samples before it: those go first, this entry next time.
        if ((e->gap.any() || up.any()) && pending_) {
          held_ = std::move(e);
          return flush(out);
        }
        last_block_ = b.block_seq();
        if (e->gap.any()) put_gap(e->gap);
        if (up.any()) put_gap(up);
        batch_.set_run_id(b.run_id());
        batch_.set_axis(b.axis());
        const bool was_empty = batch_.r_size() == 0;
        if (was_empty) batch_.set_block_seq(b.block_seq());
        for (std::uint32_t i = 0; i < b.count(); ++i) {
          const std::uint64_t k = b.first_k() + i;
          if (k % dec_ != 0) continue;
          if (batch_.r_size() == 0) batch_.set_first_k(k);
          batch_.add_r(b.r()[i]);
          batch_.add_y_m(b.y_m()[i]);
          batch_.add_y(b.y()[i]);
          batch_.add_u(b.u()[i]);
        }
        if (was_empty && batch_.r_size() > 0) pending_since_ = Clock::now();
        if (batch_.r_size() > 0) pending_ = true;
        // A batch holds at least kBatchSamples or what came within kBatchAge: in real time
        // two or three 5 ms blocks per message, up to five when blocks come faster (lockstep,
        // a backlog) — fewer writes and TLS records than a message per block.
        if (pending_ && (batch_.r_size() >= kBatchSamples || Clock::now() - pending_since_ > kBatchAge))
          return flush(out);
        continue;
      }
      if (pending_) return Clock::now() - pending_since_ > kBatchAge ? flush(out) : Step::kNone;
      return at_end(out) ? Step::kLast : Step::kNone;
    }
  }

 private:
  // Blocks lost upstream (the loop or DDS), or before the gateway's history of the run.
  Gap upstream(const msg::SampleBlock& b, const Gap& dropped) const {
    Gap up;
    if (last_block_) {
      const std::uint64_t expected = *last_block_ + 1 + dropped.items;
      if (b.block_seq() > expected) {
        up.items = b.block_seq() - expected;
        up.samples = up.items * msg::kBlockSamples;
        up.from_k = b.first_k() - up.samples;
        up.cause = "upstream";
      }
    } else if (b.block_seq() > dropped.items) {  // the run began before the gateway's history of it
      up.items = b.block_seq() - dropped.items;
      up.samples = b.first_k();
      up.from_k = 0;
      up.cause = "history";
    }
    return up;
  }
  void put_gap(const Gap& g) {
    auto* o = batch_.mutable_gap();
    o->set_items(o->items() + g.items);
    o->set_samples(o->samples() + g.samples);
    if (o->from_k() == 0 || g.from_k < o->from_k()) o->set_from_k(g.from_k);
    o->set_cause(o->cause().empty() ? g.cause : (o->cause() == g.cause ? o->cause() : o->cause() + "+" + g.cause));
    pending_ = true;
  }
  Step flush(v1::SampleBatch& out) {
    batch_.set_seq(seq_++);
    batch_.set_stride(dec_);
    pending_ = false;
    out.Swap(&batch_);
    batch_.Clear();
    return Step::kWrite;
  }
  // The run ended and everything of it was sent (or 1.5 s passed): the last message, with
  // what is missing and the summary, into `out`.
  bool at_end(v1::SampleBatch& out) {
    std::uint64_t expected = 0;
    Clock::time_point at;
    if (!sub_->finished(expected, at)) return false;
    Gap trailing;
    const bool drained = sub_->done(trailing);
    // Blocks accounted for: those received and those dropped after the last received.
    const std::uint64_t seen = (last_block_ ? *last_block_ + 1 : 0) + trailing.items;
    const bool all = seen >= expected;
    if (!drained || (!all && Clock::now() - at <= std::chrono::milliseconds(1500))) return false;
    if (trailing.any()) put_gap(trailing);
    if (!all && expected > 0) {
      Gap tail;
      tail.items = expected - seen;
      tail.samples = tail.items * msg::kBlockSamples;
      tail.cause = "upstream";
      put_gap(tail);
    }
    batch_.set_run_id(sub_->run_id());
    batch_.set_axis(sub_->axis());
    batch_.set_end_of_run(true);
    if (auto rec = link_.run(sub_->run_id()); rec && rec->summary)
      fill_summary(*rec->summary, rec->last_estimate, batch_.mutable_summary());
    flush(out);
    return true;
  }

  StageLink& link_;
  std::shared_ptr<SampleSubscription> sub_;
  std::uint32_t dec_;
  const std::atomic<bool>& stopping_;
  std::uint64_t seq_ = 0;
  std::optional<std::uint64_t> last_block_;
  std::optional<SampleSubscription::Entry> held_;  // popped, to go after the batch before it
  v1::SampleBatch batch_;
  bool pending_ = false;
  Clock::time_point pending_since_{};
};

// A live stream of estimates and theta_c: one message per item.
class EstimateStream {
 public:
  EstimateStream(StageLink& link, std::shared_ptr<EstimateSubscription> sub, const std::atomic<bool>& stopping)
      : link_(link), sub_(std::move(sub)), stopping_(stopping) {}
  ~EstimateStream() { link_.unsubscribe(sub_); }
  EstimateStream(const EstimateStream&) = delete;
  EstimateStream& operator=(const EstimateStream&) = delete;

  Step next(v1::EstimateEvent& ev, Status& end) {
    if (stopping_.load()) {
      end = unavailable("the gateway is shutting down");
      return Step::kEnd;
    }
    if (auto e = sub_->pop(std::chrono::milliseconds(0))) {
      ev.set_seq(seq_++);
      if (e->gap.any()) {
        ev.mutable_gap()->set_items(e->gap.items);
        ev.mutable_gap()->set_samples(e->gap.samples);
        ev.mutable_gap()->set_from_k(e->gap.from_k);
        ev.mutable_gap()->set_cause(e->gap.cause);
      }
      const EstimateItem& it = *e->item;
      const msg::ThetaSlot& x = it.s();
      ev.set_run_id(it.m->run_id());
      ev.set_axis(it.m->axis());
      if (!it.theta) {
        auto* o = ev.mutable_estimate();
        o->set_k(x.k());
        o->set_b0(x.b0());
        o->set_a1(x.a1());
        o->set_a0(x.a0());
        o->set_normalised_error(x.normalised_error());
        o->set_theta_sequence(x.sequence_number());
        o->set_refusals(it.m->refusals());
        o->set_adapting(it.m->adapting());
      } else {
        auto* o = ev.mutable_theta();
        o->set_sequence(x.sequence_number());
        o->set_valid_from(x.valid_from());
        for (double v : x.theta1()) o->mutable_theta()->add_theta1(v);
        for (double v : x.theta2()) o->mutable_theta()->add_theta2(v);
        o->mutable_theta()->set_theta3(x.theta3());
        o->mutable_theta()->set_c0(x.c0());
        o->mutable_mapped_from()->set_b0(x.b0());
        o->mutable_mapped_from()->set_a1(x.a1());
        o->mutable_mapped_from()->set_a0(x.a0());
      }
      return Step::kWrite;
    }
    std::uint64_t expected = 0;
    Clock::time_point at;
    Gap trailing;
    if (!sub_->finished(expected, at) || !sub_->done(trailing) || Clock::now() - at <= std::chrono::milliseconds(500))
      return Step::kNone;
    ev.set_seq(seq_++);
    ev.set_run_id(sub_->run_id());
    ev.set_axis(sub_->axis());
    ev.set_end_of_run(true);
    if (trailing.any()) {
      ev.mutable_gap()->set_items(trailing.items);
      ev.mutable_gap()->set_cause(trailing.cause);
    }
    return Step::kLast;
  }

 private:
  StageLink& link_;
  std::shared_ptr<EstimateSubscription> sub_;
  const std::atomic<bool>& stopping_;
  std::uint64_t seq_ = 0;
};
}  // namespace

grpc::ServerWriteReactor<v1::SampleBatch>* LabService::StreamSamples(grpc::CallbackServerContext* ctx,
                                                                     const v1::StreamSamplesRequest* req) {
  using Refused = RefusedWriter<v1::SampleBatch>;
  Caller c;
  if (Status st = authenticate(ctx, Role::kViewer, c); !st.ok()) return new Refused(st);
  const std::uint32_t dec = req->decimate() == 0 ? 1 : req->decimate();
  if (dec > 40000) return new Refused(invalid("decimate = " + std::to_string(dec) + " is out of range [1, 40000] (0: 1)"));
  const std::uint32_t cap = req->max_queue() == 0 ? 4096 : req->max_queue();
  if (cap > 65536)
    return new Refused(invalid("max_queue = " + std::to_string(cap) + " is out of range [1, 65536] (0: 4096)"));
  std::shared_ptr<SampleSubscription> sub;
  if (Status st = open_stream(req->run(), cap, req->axis(), sub); !st.ok()) return new Refused(st);
  auto stream = std::make_shared<SampleStream>(link_, std::move(sub), dec, stopping_);
  return pumped<v1::SampleBatch>(
      [stream](v1::SampleBatch& out, Status& end) { return stream->next(out, end); });
}

grpc::ServerWriteReactor<v1::EstimateEvent>* LabService::StreamEstimates(grpc::CallbackServerContext* ctx,
                                                                         const v1::StreamEstimatesRequest* req) {
  using Refused = RefusedWriter<v1::EstimateEvent>;
  Caller c;
  if (Status st = authenticate(ctx, Role::kViewer, c); !st.ok()) return new Refused(st);
  const std::uint32_t cap = req->max_queue() == 0 ? 50000 : req->max_queue();
  if (cap > 1000000)
    return new Refused(invalid("max_queue = " + std::to_string(cap) + " is out of range [1, 1000000] (0: 50000)"));
  std::shared_ptr<EstimateSubscription> sub;
  if (Status st = open_stream(req->run(), cap, req->axis(), sub); !st.ok()) return new Refused(st);
  auto stream = std::make_shared<EstimateStream>(link_, std::move(sub), stopping_);
  return pumped<v1::EstimateEvent>(
      [stream](v1::EstimateEvent& out, Status& end) { return stream->next(out, end); });
}

// ---------------------------------------------------------------- scans

namespace {
// A frame's figures, from the line that completed it.
void to_proto_frame(const msg::ScanLine& l, v1::ScanFrame* f);

void to_proto(const msg::ScanLine& l, v1::ScanLine* out) {
  out->set_run_id(l.run_id());
  out->set_line(l.line());
  out->set_frame(l.frame());
  out->set_row(l.row());
  const std::uint32_t n = std::min<std::uint32_t>(l.pixels(), msg::kMaxLinePixels);
  out->mutable_trace_cmd()->Add(l.trace_cmd().begin(), l.trace_cmd().begin() + n);
  out->mutable_retrace_cmd()->Add(l.retrace_cmd().begin(), l.retrace_cmd().begin() + n);
  out->mutable_trace_meas()->Add(l.trace_meas().begin(), l.trace_meas().begin() + n);
  out->mutable_retrace_meas()->Add(l.retrace_meas().begin(), l.retrace_meas().begin() + n);
  out->set_linear_samples(l.linear_samples());
  out->set_rms_err_um(l.rms_err_um());
  out->set_max_err_um(l.max_err_um());
  out->set_rms_err_pct(l.rms_err_pct());
  out->set_max_err_pct(l.max_err_pct());
  out->set_settle_s(l.settle_s());
  out->set_settled(l.settled());
  if (l.frame_complete()) to_proto_frame(l, out->mutable_frame_done());
}

void to_proto_frame(const msg::ScanLine& l, v1::ScanFrame* f) {
  f->set_frame(l.frame());
  f->set_rms_err_um(l.frame_rms_err_um());
  f->set_max_err_um(l.frame_max_err_um());
  f->set_rms_err_pct(l.frame_rms_err_pct());
  f->set_max_err_pct(l.frame_max_err_pct());
  f->set_settle_mean_s(l.frame_settle_mean_s());
  f->set_settle_max_s(l.frame_settle_max_s());
  f->set_unsettled(l.frame_unsettled());
  f->set_mismatch_px(l.frame_mismatch_px());
  f->set_mismatch_measured_px(l.frame_mismatch_measured_px());
  f->set_usable_fraction(l.frame_usable_fraction());
}
}  // namespace

Status LabService::scan_run(const std::string& run_field, RunRecord& rec, loop::RunSpec& spec) const {
  std::uint64_t id = 0;
  try {
    id = lab::parse_run_name(run_field, "run");
  } catch (const std::invalid_argument& e) {
    return invalid(e.what());
  }
  std::optional<RunRecord> r = id == 0 ? link_.snapshot().run : link_.run(id);
  if (!r) return {StatusCode::NOT_FOUND, (id ? lab::run_name(id) : std::string("runs/current")) + ": no such run known to this gateway"};
  rec = std::move(*r);
  spec = dds::from_msg(rec.info.spec());
  if (!spec.raster())
    return precondition(lab::run_name(rec.info.run_id()) + " is not a scan (experiment.reference = " +
                        loop::to_string(spec.reference) + "; a scan is a run with reference raster)");
  return Status::OK;
}

Status LabService::GetScan(grpc::ServerContext* ctx, const v1::GetScanRequest* req, v1::Scan* resp) {
  Caller c;
  if (Status st = authenticate(ctx, Role::kViewer, c); !st.ok()) return st;
  RunRecord rec;
  loop::RunSpec spec;
  if (Status st = scan_run(req->run(), rec, spec); !st.ok()) return st;
  const std::uint64_t id = rec.info.run_id();
  if (req->has_frame() && spec.frames > 0 && req->frame() >= static_cast<std::uint32_t>(spec.frames))
    return invalid("frame = " + std::to_string(req->frame()) + " is out of range [0, " + std::to_string(spec.frames - 1) + "]");
  const auto lines = link_.scan_lines(id, 0, std::nullopt);
  resp->set_run_id(id);
  resp->set_active(rec.info.active() && !rec.summary);
  resp->set_lines_done(static_cast<std::uint32_t>(lines.size()));
  resp->set_lines_total(static_cast<std::uint32_t>(spec.lines * spec.frames));
  resp->set_lines_per_frame(static_cast<std::uint32_t>(spec.lines));
  resp->set_pixels(static_cast<std::uint32_t>(spec.pixels));
  resp->set_frames(static_cast<std::uint32_t>(spec.frames));
  resp->set_line_rate_hz(spec.fr_hz);
  resp->set_range_um(2.0 * spec.amplitude_um);
  resp->set_slow_range_um(spec.slow_range_um);
  const double left = resp->lines_total() > resp->lines_done() ? resp->lines_total() - resp->lines_done() : 0;
  resp->set_time_left_s(resp->active() ? left / spec.fr_hz : 0.0);
  if (rec.summary) {
    resp->set_end(dds::to_string(rec.summary->end()));
    resp->set_reason(rec.summary->reason().to_string());
  }
  // The images' axes: the scan's own trajectory (what the loop scanned).
  try {
    const sim::ScanConfig sc = sim::scan_config(sim::from_config(dds::from_msg(rec.info.config()), spec));
    const scan::Trajectory t(sc.trajectory);
    for (int p = 0; p < spec.pixels; ++p) resp->add_x_um(t.pixel_x_um(p));
    for (int n = 0; n < spec.lines; ++n) resp->add_y_um(t.row_y_um(n));
  } catch (const std::invalid_argument& e) {
    return {StatusCode::INTERNAL, lab::run_name(id) + ": its scan cannot be rebuilt here: " + e.what()};
  }
  for (const auto& l : lines) {
    if (l->frame_complete()) to_proto_frame(*l, resp->add_frames_done());
    if (req->lines() && l->line() >= req->from_line() && (!req->has_frame() || l->frame() == req->frame()))
      to_proto(*l, resp->add_lines());
  }
  return Status::OK;
}

namespace {
// A scan's lines as they come (the gateway keeps the newest raster run's): each once, in
// order; ends when the run's summary is there and every line it kept was sent.
class LineStream {
 public:
  LineStream(StageLink& link, std::uint64_t run, std::uint32_t from, const std::atomic<bool>& stopping)
      : link_(link), run_(run), next_(from), stopping_(stopping) {}
  Step next(v1::ScanLine& out, Status& end) {
    if (stopping_.load()) {
      end = unavailable("the gateway is shutting down");
      return Step::kEnd;
    }
    if (ready_.empty()) {
      ready_ = link_.scan_lines(run_, next_, std::nullopt);
      std::reverse(ready_.begin(), ready_.end());
    }
    if (!ready_.empty()) {
      const auto l = ready_.back();
      ready_.pop_back();
      out.Clear();
      to_proto(*l, &out);
      next_ = l->line() + 1;
      return Step::kWrite;
    }
    const auto rec = link_.run(run_);
    if (rec && rec->summary) {
      // Lines still on their way when the summary came are taken in a last look.
      if (!last_look_) {
        last_look_ = true;
        return Step::kNone;
      }
      end = Status::OK;
      return Step::kEnd;
    }
    return Step::kNone;
  }

 private:
  StageLink& link_;
  std::uint64_t run_;
  std::uint32_t next_;
  const std::atomic<bool>& stopping_;
  std::vector<std::shared_ptr<const msg::ScanLine>> ready_;
  bool last_look_ = false;
};
}  // namespace

grpc::ServerWriteReactor<v1::ScanLine>* LabService::StreamScanLines(grpc::CallbackServerContext* ctx,
                                                                    const v1::StreamScanLinesRequest* req) {
  using Refused = RefusedWriter<v1::ScanLine>;
  Caller c;
  if (Status st = authenticate(ctx, Role::kViewer, c); !st.ok()) return new Refused(st);
  RunRecord rec;
  loop::RunSpec spec;
  if (Status st = scan_run(req->run(), rec, spec); !st.ok()) return new Refused(st);
  auto stream = std::make_shared<LineStream>(link_, rec.info.run_id(), req->from_line(), stopping_);
  return pumped<v1::ScanLine>([stream](v1::ScanLine& out, Status& end) { return stream->next(out, end); });
}

namespace {
void to_proto(const ident::Estimate& e, v1::Uncertain* p) {
  p->set_value(e.value);
  p->set_sigma(e.sigma);
}
}  // namespace

Status LabService::GetIdentification(grpc::ServerContext* ctx, const v1::GetIdentificationRequest* req,
                                     v1::Identification* resp) {
  Caller c;
  if (Status st = authenticate(ctx, Role::kViewer, c); !st.ok()) return st;
  std::uint64_t id = 0;
  try {
    id = lab::parse_run_name(req->run(), "run");
  } catch (const std::invalid_argument& e) {
    return invalid(e.what());
  }
  if (req->has_modes() && req->modes() > 4) return invalid("modes = " + std::to_string(req->modes()) + " is out of range [0, 4]");
  if (!(req->fit_lo_hz() >= 0.0) || !(req->fit_hi_hz() >= 0.0) || (req->fit_hi_hz() > 0.0 && req->fit_hi_hz() <= req->fit_lo_hz()))
    return invalid("fit_lo_hz, fit_hi_hz = " + control::format_number(req->fit_lo_hz()) + ", " +
                   control::format_number(req->fit_hi_hz()) + " Hz: need 0 <= lo < hi (0: all the lines)");
  std::optional<RunRecord> rec = id == 0 ? link_.snapshot().run : link_.run(id);
  if (!rec) return {StatusCode::NOT_FOUND, (id ? lab::run_name(id) : std::string("runs/latest")) + ": no such run known to this gateway"};
  id = rec->info.run_id();
  const loop::RunSpec spec = dds::from_msg(rec->info.spec());
  if (!spec.identification())
    return precondition(lab::run_name(id) + " is not an identification run (its reference is " + loop::to_string(spec.reference) +
                        "; start one with reference EXCITATION)");
  if (!rec->summary) return precondition(lab::run_name(id) + " is still running: its response comes once it has completed");
  if (rec->summary->end() != msg::RUN_END_COMPLETED)
    return precondition(lab::run_name(id) + " ended " + dds::to_string(rec->summary->end()) + " (" +
                        rec->summary->reason().to_string() + "): an identification needs the whole excitation");
  const auto data = link_.ident_samples(id);
  if (!data) return precondition(lab::run_name(id) + ": its samples are no longer here (the gateway keeps the newest identification run's)");
  const config::ServiceConfig cfg = dds::from_msg(rec->info.config());
  ident::ExcitationSpec xs = spec.excitation;
  xs.fs = cfg.estimator.spec.fs;
  const std::uint64_t n = ident::excitation_length(xs);
  if (data->overflow || data->u.size() < n)
    return precondition(lab::run_name(id) + ": " + std::to_string(std::min<std::uint64_t>(data->u.size(), n)) + " of its " +
                        std::to_string(n) + " samples reached the gateway in order from k = 0 (" + std::to_string(data->samples) +
                        " in all)" + (data->overflow ? "; longer than the gateway keeps" : ""));
  ident::FitOptions fo;
  fo.fc_hz = cfg.estimator.spec.omega_c / (2.0 * M_PI);
  fo.fs = cfg.estimator.spec.fs;
  fo.fit_fc = req->fit_fc();
  fo.max_modes = req->has_modes() ? static_cast<int>(req->modes()) : 2;
  fo.f_lo_hz = req->fit_lo_hz();
  fo.f_hi_hz = req->fit_hi_hz() > 0.0 ? req->fit_hi_hz() : 1e300;
  // The response and the fit on the heavy workers (below the loop's priority), as design queries.
  std::string failed;
  auto done = heavy_.submit([&] {
    const ident::Excitation x = ident::make_excitation(xs);
    const ident::FrequencyResponse fr = ident::estimate_response(x, data->u, data->y);
    resp->set_run(lab::run_name(id));
    resp->set_excitation(static_cast<v1::ExcitationKind>(config::wire_number(spec.excitation.kind)));
    resp->set_open_loop(spec.open_loop);
    resp->set_payload(spec.payload_at_start);
    resp->set_samples(n);
    for (std::size_t j = 0; j < fr.f_hz.size(); ++j) {
      resp->add_f_hz(fr.f_hz[j]);
      resp->add_re(fr.h[j].real());
      resp->add_im(fr.h[j].imag());
      resp->add_coherence(fr.coherence[j]);
    }
    resp->set_averages(static_cast<std::uint32_t>(fr.averages));
    resp->set_fs_hz(fo.fs);
    if (req->response_only()) return;
    const ident::FitResult f = ident::fit_response(fr, fo);
    resp->set_fitted(true);
    to_proto(f.b0, resp->mutable_b0());
    to_proto(f.a1, resp->mutable_a1());
    to_proto(f.a0, resp->mutable_a0());
    to_proto(f.f0_hz, resp->mutable_f0_hz());
    to_proto(f.zeta, resp->mutable_zeta());
    to_proto(f.dc_gain, resp->mutable_dc_gain_um_per_v());
    if (f.fc_hz) to_proto(*f.fc_hz, resp->mutable_fc_hz());
    resp->set_fc_used_hz(f.model.fc_hz);
    for (const auto& m : f.modes) {
      auto* p = resp->add_modes();
      to_proto(m.f_hz, p->mutable_f_hz());
      to_proto(m.zeta, p->mutable_zeta());
      to_proto(m.gain_um_per_v, p->mutable_gain_um_per_v());
    }
    resp->set_lines(static_cast<std::uint32_t>(f.lines));
    resp->set_rms_db(f.rms_db);
    resp->set_rms_deg(f.rms_deg);
    resp->set_max_db(f.max_db);
    resp->set_max_deg(f.max_deg);
  });
  if (!done) return busy();
  try {
    done->get();
  } catch (const std::invalid_argument& e) {
    return precondition(lab::run_name(id) + ": " + e.what());
  } catch (const std::exception& e) {
    return {StatusCode::INTERNAL, lab::run_name(id) + ": its identification failed: " + e.what()};
  }
  return Status::OK;
}

}  // namespace nanomrac::gateway
