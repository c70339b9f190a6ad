// LabService: recordings (start, stop, list, get, download) and the recorder's status.
#include "lab_service.hpp"

#include <fcntl.h>
#include <sys/stat.h>
#include <unistd.h>

#include <algorithm>
#include <cerrno>
#include <cmath>
#include <cstring>
#include <sstream>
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

// ---------------------------------------------------------------- recordings

namespace {

constexpr std::chrono::seconds kRecorderFresh{3};    // a recorder status this young names the open file
const char* const kNoDirectory =
    "the gateway has no --recordings directory (start it with --recordings DIR, the directory mrac-recorder "
    "writes into)";

std::string base_name(const std::string& p) {
  const auto slash = p.rfind('/');
  return slash == std::string::npos ? p : p.substr(slash + 1);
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
  const bool recent = RecordingStore::written_recently(r.file);  // with no summary: being written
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
  out->set_sample(r.sample);
  out->set_operator_(r.operator_name);
  std::stringstream tags(r.tags);
  for (std::string t; std::getline(tags, t, ',');)
    if (!t.empty()) out->add_tags(t);
  out->set_preset(r.preset);
  out->set_notes_revision(r.notes_revision);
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

}  // namespace nanomrac::gateway
