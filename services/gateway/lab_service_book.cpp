// LabService: the run book (run_book.hpp) — experiment presets, the runs' notes, the runs
// kept across restarts — and the run listing and search over it and the link's runs.
#include <chrono>

#include <spdlog/spdlog.h>

#include "lab_service.hpp"
#include "lab_service_internal.hpp"

namespace nanomrac::gateway {

using grpc::Status;
using grpc::StatusCode;
using namespace internal;  // NOLINT: the gateway's own helpers

namespace {

std::int64_t now_ms() {
  return std::chrono::duration_cast<std::chrono::milliseconds>(std::chrono::system_clock::now().time_since_epoch())
      .count();
}

// A run the book holds as active that the link does not know: it ended while this gateway
// did not see it (the gateway restarted during it, or the loop vanished).
v1::Run unseen_end(v1::Run r) {
  if (r.active() || !r.has_summary()) {
    r.set_active(false);
    if (!r.has_summary() || r.summary().end() == v1::RUN_END_UNSPECIFIED) {
      r.mutable_summary()->set_end(v1::RUN_END_LOST);
      r.mutable_summary()->set_reason("its end was not seen by this gateway (restarted during the run, or the loop vanished)");
    }
  }
  return r;
}

}  // namespace

void LabService::sync_book() {
  const std::uint64_t version = link_.version();
  if (version == book_seen_) return;
  bool all_written = true;
  std::map<std::uint64_t, int> now;
  for (const RunRecord& r : link_.runs()) {
    const std::uint64_t id = r.info.run_id() != 0 ? r.info.run_id() : (r.summary ? r.summary->run_id() : 0);
    if (id == 0) continue;
    const int state = r.summary ? 2 : 1;
    now[id] = state;
    if (auto it = book_synced_.find(id); it != book_synced_.end() && it->second == state) continue;
    v1::Run live;
    fill_run(r, &live);
    try {
      book_.sync(live, now_ms(), /*durable=*/false);
    } catch (const BookError& e) {
      now[id] = 0;  // tried again at the next pass, which comes at once
      all_written = false;
      spdlog::error("mrac-gateway: {}", e.what());
    }
  }
  book_synced_ = std::move(now);
  if (all_written) book_seen_ = version;
}

void LabService::publish_notes(const v1::Run& r) const {
  msg::RunNotes n;
  n.run_id(r.run_id());
  n.revision(r.notes_revision());
  n.preset(r.preset());
  n.preset_version(r.preset_version());
  n.sample(r.notes().sample());
  n.operator_name(r.notes().operator_());
  n.notes(r.notes().notes());
  std::string tags;
  for (const auto& t : r.notes().tags()) tags += (tags.empty() ? "" : ",") + t;
  n.tags(tags);
  n.edited_by(r.notes_edited_by());
  n.edited_unix_ns(static_cast<std::uint64_t>(r.notes_edited_unix_ms()) * 1000000ULL);
  link_.publish_notes(n);
}

Status LabService::find_run(const std::string& name, v1::Run* out) const {
  std::uint64_t id = 0;
  try {
    id = lab::parse_run_name(name, "name");
  } catch (const std::invalid_argument& e) {
    return invalid(e.what());
  }
  std::optional<RunRecord> rec;
  if (id == 0) rec = link_.snapshot().run;
  else rec = link_.run(id);
  if (rec) {
    fill_run(*rec, out);
    return Status::OK;
  }
  std::optional<v1::Run> kept;
  if (id != 0) kept = book_.run(id);
  else {
    book_.visit(UINT64_MAX, [&](const v1::Run& r) {
      kept = r;
      return false;
    });
  }
  if (kept) {
    *out = unseen_end(*kept);
    return Status::OK;
  }
  return {StatusCode::NOT_FOUND, (id ? lab::run_name(id) : std::string("runs/current")) +
                                     ": no such run known to this gateway (its run book has " +
                                     std::to_string(book_.run_count()) + " runs)"};
}

Status LabService::GetRun(grpc::ServerContext* ctx, const v1::GetRunRequest* req, v1::Run* resp) {
  Caller c;
  if (Status st = authenticate(ctx, Role::kViewer, c); !st.ok()) return st;
  return find_run(req->name(), resp);
}

Status LabService::ListRuns(grpc::ServerContext* ctx, const v1::ListRunsRequest* req, v1::ListRunsResponse* resp) {
  Caller c;
  if (Status st = authenticate(ctx, Role::kViewer, c); !st.ok()) return st;
  if (Status st = check_request(*req); !st.ok()) return st;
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
  RunFilter filter;
  try {
    filter = RunFilter::from(*req);
  } catch (const BookError& e) {
    return book_status(e);
  }
  // The link's runs (the live view) over the book's copies, newest first; each converted only
  // when the listing reaches it (a page of 20 converts about 20, not the link's 256).
  const std::vector<RunRecord> records = link_.runs();
  std::map<std::uint64_t, const RunRecord*, std::greater<>> live;
  for (const auto& r : records)
    if (r.info.run_id() != 0 && r.info.run_id() < below) live[r.info.run_id()] = &r;
  bool full = false;
  const auto emit = [&](const v1::Run& r) {
    if (full || !filter.matches(r)) return;
    if (static_cast<std::size_t>(resp->runs_size()) == size) {
      resp->set_next_page_token(std::to_string(resp->runs(resp->runs_size() - 1).run_id()));
      full = true;
      return;
    }
    *resp->add_runs() = r;
  };
  const auto emit_live = [&](const RunRecord& r, const v1::Run* kept) {
    v1::Run x;
    fill_run(r, kept, &x);  // (the book is locked here: its copy is `kept`)
    emit(x);
  };
  auto li = live.begin();
  book_.visit(below, [&](const v1::Run& kept) {
    for (; li != live.end() && li->first > kept.run_id() && !full; ++li) emit_live(*li->second, nullptr);
    if (full) return false;
    if (li != live.end() && li->first == kept.run_id()) emit_live(*(li++)->second, &kept);
    else emit(unseen_end(kept));
    return !full;
  });
  for (; li != live.end() && !full; ++li) emit_live(*li->second, nullptr);
  return Status::OK;
}

Status LabService::UpdateRunNotes(grpc::ServerContext* ctx, const v1::UpdateRunNotesRequest* req, v1::Run* resp) {
  return mutate(ctx, "UpdateRunNotes", Role::kOperator, false, req->request_id(), resp,
                [&](const Caller& caller, Outcome& o) {
                  v1::Run run;
                  if (Status st = find_run(req->name(), &run); !st.ok()) return st;
                  try {
                    const v1::Run kept = book_.update_notes(run.run_id(), *req, caller.who.name, now_ms());
                    publish_notes(kept);
                    *resp = run;
                    book_.decorate(*resp);
                  } catch (const BookError& e) {
                    return book_status(e);
                  }
                  o.run_id = run.run_id();
                  o.detail = "notes of " + run.name() + ": revision " + std::to_string(resp->notes_revision());
                  return Status::OK;
                });
}

// ---------------------------------------------------------------- presets

Status LabService::CreatePreset(grpc::ServerContext* ctx, const v1::CreatePresetRequest* req, v1::Preset* resp) {
  return mutate(ctx, "CreatePreset", Role::kOperator, false, req->request_id(), resp,
                [&](const Caller& caller, Outcome& o) {
                  if (Status st = check_request(*req); !st.ok()) return st;
                  try {
                    *resp = book_.create_preset(req->preset_id(), req->preset(), caller.who.name, now_ms());
                  } catch (const BookError& e) {
                    return book_status(e);
                  }
                  o.detail = "created " + resp->name() + " (version 1)";
                  return Status::OK;
                });
}

Status LabService::UpdatePreset(grpc::ServerContext* ctx, const v1::UpdatePresetRequest* req, v1::Preset* resp) {
  return mutate(ctx, "UpdatePreset", Role::kOperator, false, req->request_id(), resp,
                [&](const Caller& caller, Outcome& o) {
                  if (Status st = check_request(*req); !st.ok()) return st;
                  try {
                    *resp = book_.update_preset(req->preset().name(), req->preset(), req->expected_version(),
                                                caller.who.name, now_ms());
                  } catch (const BookError& e) {
                    return book_status(e);
                  }
                  o.detail = "updated " + resp->name() + " (version " + std::to_string(resp->version()) + ")";
                  return Status::OK;
                });
}

Status LabService::GetPreset(grpc::ServerContext* ctx, const v1::GetPresetRequest* req, v1::Preset* resp) {
  Caller c;
  if (Status st = authenticate(ctx, Role::kViewer, c); !st.ok()) return st;
  try {
    *resp = book_.preset(req->name(), req->version());
  } catch (const BookError& e) {
    return book_status(e);
  }
  return Status::OK;
}

Status LabService::ListPresets(grpc::ServerContext* ctx, const v1::ListPresetsRequest*, v1::ListPresetsResponse* resp) {
  Caller c;
  if (Status st = authenticate(ctx, Role::kViewer, c); !st.ok()) return st;
  for (auto& p : book_.presets()) *resp->add_presets() = std::move(p);
  return Status::OK;
}

Status LabService::DeletePreset(grpc::ServerContext* ctx, const v1::DeletePresetRequest* req,
                                v1::DeletePresetResponse* resp) {
  return mutate(ctx, "DeletePreset", Role::kOperator, false, req->request_id(), resp, [&](const Caller&, Outcome& o) {
    try {
      resp->set_versions(book_.delete_preset(req->name()));
    } catch (const BookError& e) {
      return book_status(e);
    }
    resp->set_name(req->name());
    o.detail = "deleted " + req->name() + " (" + std::to_string(resp->versions()) + " versions)";
    return Status::OK;
  });
}

}  // namespace nanomrac::gateway
