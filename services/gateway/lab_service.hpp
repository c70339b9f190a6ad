#pragma once
// The gRPC side of mrac-gateway: nanomrac.lab.v1.Lab (idl/nanomrac/lab/v1/lab.proto) on
// top of the DDS mirror (stage_link.hpp). Every call: authenticate (bearer token ->
// identity and role), check the role, check every field of the request (finite numbers,
// known enum values, ranges, sizes), then act. Mutations additionally: the operator lease
// (lease.hpp), exactly once per (caller, method, request_id), one at a time, and an audit
// entry (log + DDS topic nanomrac/audit) whatever the result. Recordings: mrac-recorder's
// files in the directory the gateway shares with it (recordings.hpp). docs/gateway.md.

#include <atomic>
#include <chrono>
#include <list>
#include <map>
#include <mutex>
#include <string>

#include <grpcpp/grpcpp.h>

#include "auth.hpp"
#include "heavy_work.hpp"
#include "config/service_config.hpp"
#include "lease.hpp"
#include "nanomrac/lab/v1/lab.grpc.pb.h"
#include "recordings.hpp"
#include "run_book.hpp"
#include "stage_link.hpp"
#include "stream_pump.hpp"

namespace nanomrac::gateway {

namespace v1 = ::nanomrac::lab::v1;

struct ServiceLimits {
  std::chrono::milliseconds command_timeout{5000};  // a node's reply, unless the deadline is sooner
  std::size_t max_yaml_bytes = 256 * 1024;
  std::size_t idempotency_entries = 4096;
  std::size_t download_chunk_bytes = 1 << 20;      // DownloadRecording
  AuthPolicy auth;                                 // failed authentications: rate limit and lockout
  std::size_t design_workers = 1;                  // design queries at once (heavy_work.hpp: SCHED_IDLE)
  std::size_t design_waiting = 3;                  // queued behind them; more: RESOURCE_EXHAUSTED
};

// The four long-lived streams on gRPC's callback API (stream_pump.hpp: no thread each), the
// rest synchronous.
using LabBase = v1::Lab::WithCallbackMethod_WatchStatus<v1::Lab::WithCallbackMethod_StreamSamples<
    v1::Lab::WithCallbackMethod_StreamEstimates<v1::Lab::WithCallbackMethod_StreamScanLines<v1::Lab::Service>>>>;

class LabService final : public LabBase {
 public:
  /// recordings_dir: the recorder's directory (--recordings; "" = none: the recording
  /// queries are then FAILED_PRECONDITION, Start/StopRecording still work).
  /// state_dir: the run book's directory (--state-dir; run_book.hpp), "" = kept in memory only.
  LabService(StageLink& link, TokenStore tokens, ServiceLimits limits = {}, std::string recordings_dir = "",
             std::string state_dir = "");
  /// Ends every stream (shutdown).
  void stop() { stopping_.store(true); }

  grpc::Status GetStatus(grpc::ServerContext*, const v1::GetStatusRequest*, v1::StageStatus*) override;
  grpc::ServerWriteReactor<v1::StageStatus>* WatchStatus(grpc::CallbackServerContext*,
                                                         const v1::WatchStatusRequest*) override;
  grpc::Status GetConfig(grpc::ServerContext*, const v1::GetConfigRequest*, v1::Configuration*) override;
  grpc::Status ValidateConfig(grpc::ServerContext*, const v1::ValidateConfigRequest*,
                              v1::ValidateConfigResponse*) override;
  grpc::Status ApplyConfig(grpc::ServerContext*, const v1::ApplyConfigRequest*, v1::ApplyConfigResponse*) override;
  grpc::Status AnalyzeDesign(grpc::ServerContext*, const v1::AnalyzeDesignRequest*, v1::DesignReport*) override;
  grpc::Status SearchDesignGrid(grpc::ServerContext*, const v1::SearchDesignGridRequest*,
                                v1::SearchDesignGridResponse*) override;
  grpc::Status StartRun(grpc::ServerContext*, const v1::StartRunRequest*, v1::Run*) override;
  grpc::Status StopRun(grpc::ServerContext*, const v1::StopRunRequest*, v1::Run*) override;
  grpc::Status Abort(grpc::ServerContext*, const v1::AbortRequest*, v1::CommandResult*) override;
  grpc::Status ClearFault(grpc::ServerContext*, const v1::ClearFaultRequest*, v1::CommandResult*) override;
  grpc::Status SetPayload(grpc::ServerContext*, const v1::SetPayloadRequest*, v1::CommandResult*) override;
  grpc::Status UploadWaveform(grpc::ServerContext*, const v1::UploadWaveformRequest*, v1::Waveform*) override;
  grpc::Status FreezeAdaptation(grpc::ServerContext*, const v1::FreezeAdaptationRequest*,
                                v1::CommandResult*) override;
  grpc::Status ResumeAdaptation(grpc::ServerContext*, const v1::ResumeAdaptationRequest*,
                                v1::CommandResult*) override;
  grpc::Status ResetEstimator(grpc::ServerContext*, const v1::ResetEstimatorRequest*, v1::CommandResult*) override;
  grpc::Status GetRun(grpc::ServerContext*, const v1::GetRunRequest*, v1::Run*) override;
  grpc::Status ListRuns(grpc::ServerContext*, const v1::ListRunsRequest*, v1::ListRunsResponse*) override;
  grpc::Status UpdateRunNotes(grpc::ServerContext*, const v1::UpdateRunNotesRequest*, v1::Run*) override;
  grpc::Status CreatePreset(grpc::ServerContext*, const v1::CreatePresetRequest*, v1::Preset*) override;
  grpc::Status UpdatePreset(grpc::ServerContext*, const v1::UpdatePresetRequest*, v1::Preset*) override;
  grpc::Status GetPreset(grpc::ServerContext*, const v1::GetPresetRequest*, v1::Preset*) override;
  grpc::Status ListPresets(grpc::ServerContext*, const v1::ListPresetsRequest*, v1::ListPresetsResponse*) override;
  grpc::Status DeletePreset(grpc::ServerContext*, const v1::DeletePresetRequest*, v1::DeletePresetResponse*) override;
  grpc::ServerWriteReactor<v1::SampleBatch>* StreamSamples(grpc::CallbackServerContext*,
                                                           const v1::StreamSamplesRequest*) override;
  grpc::ServerWriteReactor<v1::EstimateEvent>* StreamEstimates(grpc::CallbackServerContext*,
                                                               const v1::StreamEstimatesRequest*) override;
  grpc::Status GetScan(grpc::ServerContext*, const v1::GetScanRequest*, v1::Scan*) override;
  grpc::Status GetIdentification(grpc::ServerContext*, const v1::GetIdentificationRequest*, v1::Identification*) override;
  grpc::ServerWriteReactor<v1::ScanLine>* StreamScanLines(grpc::CallbackServerContext*,
                                                          const v1::StreamScanLinesRequest*) override;
  grpc::Status StartRecording(grpc::ServerContext*, const v1::StartRecordingRequest*, v1::Recording*) override;
  grpc::Status StopRecording(grpc::ServerContext*, const v1::StopRecordingRequest*,
                             v1::StopRecordingResponse*) override;
  grpc::Status ListRecordings(grpc::ServerContext*, const v1::ListRecordingsRequest*,
                              v1::ListRecordingsResponse*) override;
  grpc::Status GetRecording(grpc::ServerContext*, const v1::GetRecordingRequest*, v1::Recording*) override;
  grpc::Status DownloadRecording(grpc::ServerContext*, const v1::DownloadRecordingRequest*,
                                 grpc::ServerWriter<v1::RecordingChunk>*) override;
  grpc::Status GetRecorderStatus(grpc::ServerContext*, const v1::GetRecorderStatusRequest*,
                                 v1::RecorderStatus*) override;
  grpc::Status AcquireLease(grpc::ServerContext*, const v1::AcquireLeaseRequest*, v1::Lease*) override;
  grpc::Status RenewLease(grpc::ServerContext*, const v1::RenewLeaseRequest*, v1::Lease*) override;
  grpc::Status ReleaseLease(grpc::ServerContext*, const v1::ReleaseLeaseRequest*, v1::Lease*) override;
  grpc::Status BreakLease(grpc::ServerContext*, const v1::BreakLeaseRequest*, v1::Lease*) override;
  grpc::Status GetLease(grpc::ServerContext*, const v1::GetLeaseRequest*, v1::Lease*) override;

  /// The web panel's login (web_panel.hpp): `token` checked as a call's bearer token is, by
  /// the same token store, counted against `peer`'s host on failure (the same lockout) and
  /// audited as method "WebLogin". OK: `who` is the token's identity (any role).
  grpc::Status web_login(std::string_view token, const std::string& peer, Identity& who) const;
  /// The metadata key the web panel names its browser's address with, on its in-process calls
  /// (taken as the caller's peer only from an in-process caller: audit and lockout by host).
  static constexpr const char* kWebPeerKey = "x-nanomrac-web-peer";

 private:
  struct Caller {
    Identity who;
    std::string peer;
    bool locked_out = false;  // refused before its token was looked at (AuthGuard)
  };
  // What a mutation's body reports for the audit.
  struct Outcome {
    std::string detail;
    std::uint64_t run_id = 0;
    std::uint64_t config_id = 0;
  };
  /// The caller's identity and role; a refusal is audited (method: the call's name) and,
  /// when unauthenticated, counted against the client's host (AuthGuard: lockout).
  grpc::Status authenticate(grpc::ServerContextBase* ctx, Role need, Caller& out, const char* method = "read",
                            const std::string& request_id = "") const;
  grpc::Status check_token(grpc::ServerContextBase* ctx, Role need, Caller& out) const;
  /// check_token's rules on a peer and the authorization header(s) it sent.
  grpc::Status check_header(const std::string& peer, std::size_t headers, std::string_view authorization, Role need,
                            Caller& out) const;
  /// authenticate's audit and lockout of a refusal `st`.
  grpc::Status refused(Caller& out, grpc::Status st, const char* method, const std::string& request_id) const;
  template <typename Resp, typename Body>
  grpc::Status mutate(grpc::ServerContext* ctx, const char* method, Role need, bool need_lease,
                      const std::string& request_id, Resp* resp, Body&& body, bool urgent = false);
  grpc::Status command(grpc::ServerContext* ctx, msg::Command c, bool in_process_twin, v1::CommandResult* out,
                       Outcome& o, bool urgent = false);
  // A mutation that is one node command (abort, clear fault, payload, estimator commands).
  grpc::Status node_command(grpc::ServerContext* ctx, const char* method, bool need_lease, msg::Command cmd,
                            bool in_process_twin, const std::string& request_id, v1::CommandResult* resp,
                            bool urgent = false);
  // The scan a request names (runs/{id} or runs/current): its record and spec, or why not
  // (INVALID_ARGUMENT, NOT_FOUND, FAILED_PRECONDITION for a run that is not a raster).
  grpc::Status scan_run(const std::string& run_field, RunRecord& rec, loop::RunSpec& spec) const;
  // A live stream's subscription: run "" (the active, else the next), runs/current or runs/{id}.
  template <typename Sub>
  grpc::Status open_stream(const std::string& run_field, std::size_t capacity, std::uint32_t axis, std::shared_ptr<Sub>& sub);
  // A stream fed by `produce` on the stream pump (stream_pump.hpp): the reactor to return.
  template <typename Msg, typename Producer>
  grpc::ServerWriteReactor<Msg>* pumped(Producer produce) {
    auto w = std::make_unique<PumpedWriter<Msg>>(std::move(produce));
    auto* r = w.get();
    pump_.add(std::move(w));
    return r;
  }
  void fill_status(v1::StageStatus* s, const std::string& who);
  /// A run as the link has it, with the run book's fields (notes, preset, times).
  void fill_run(const RunRecord& r, v1::Run* out) const;
  /// The same with the book's copy `kept` in hand (nullptr: none), inside a RunBook::visit.
  static void fill_run(const RunRecord& r, const v1::Run* kept, v1::Run* out);
  /// The link's side alone (spec, clock, configuration, summary).
  static void fill_link(const RunRecord& r, v1::Run* out);
  /// The run named (runs/{id}, runs/current, runs/latest) from the link, else the run book
  /// (a run the book says is active that the link does not know ended unseen: lost).
  grpc::Status find_run(const std::string& name, v1::Run* out) const;
  /// Keeps the link's runs in the run book as they start and end: on the stream pump every
  /// kBookSync, a pass only when the link changed, and then two small files per run at most
  /// (written without fsync: the run's end is also in its recording and on DDS; what a user
  /// writes — presets, notes — is synced on its call's thread). No thread of its own.
  void sync_book();
  static constexpr std::chrono::milliseconds kBookSync{200};
  std::uint64_t book_seen_ = 0;              // the link's version of the last pass (pump thread)
  std::map<std::uint64_t, int> book_synced_; // run -> 1 active, 2 ended: what the book has
  /// The run's notes on nanomrac/run/notes (the recorder's copy).
  void publish_notes(const v1::Run& r) const;
  // A recorder command (CMD_RECORD_START / _STOP): its reply, or the status to answer.
  grpc::Status recorder_command(grpc::ServerContext* ctx, msg::Command c, msg::CommandReply& reply, Outcome& o);
  // `current`: the file the recorder says it is writing ("" none).
  void fill_recording(const RecordingInfo& r, const std::string& current, v1::Recording* out) const;
  [[nodiscard]] std::string current_recording() const;
  // The file a recording name stands for, in the recordings directory.
  grpc::Status find_recording(const std::string& name, RecordingFile& out) const;
  grpc::Status config_from(const v1::ConfigSource& src, const std::string& field, config::ServiceConfig& cfg,
                           std::optional<loop::RunSpec>& experiment) const;
  /// to_dds: also on the DDS audit topic (always in the log).
  void audit(const Caller& c, const char* method, const std::string& request_id, const grpc::Status& st,
             const Outcome& o, bool to_dds = true) const;

  StageLink& link_;
  TokenStore tokens_;
  mutable AuthGuard guard_;
  ServiceLimits limits_;
  LeaseManager lease_;
  RecordingStore recordings_;
  RunBook book_;
  std::atomic<bool> stopping_{false};
  HeavyWork heavy_;  // design queries (declared after what they read)
  grpc::Status busy() const;

  std::mutex mutation_mu_;  // one mutation at a time (lease check + command)
  std::mutex urgent_mu_;    // ... except Abort, which never waits behind another mutation
  std::mutex cache_mu_;     // the answers kept for repeated request ids
  struct Cached {
    grpc::StatusCode code;
    std::string message;
    std::string response;  // serialised
  };
  std::map<std::string, Cached> done_;
  std::list<std::string> done_order_;
  StreamPump pump_;  // last: its streams use the members above, and it goes first
};

}  // namespace nanomrac::gateway
