#pragma once
// What `mrac lab`'s files share (lab_command.cpp: the views and the dispatch table;
// lab_stage.cpp: the two-axis stage's runs; lab_streams.cpp: the streams, watch and download): the gateway client (TLS, bearer token,
// deadlines), the exit-code mapping and small helpers. Internal to mrac.
#include <chrono>
#include <cerrno>
#include <cstdlib>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <memory>
#include <ostream>
#include <sstream>
#include <string>

#include <google/protobuf/util/json_util.h>
#include <grpcpp/grpcpp.h>

#include "grpc/health/v1/health.grpc.pb.h"
#include "lab/convert.hpp"
#include "lab_command.hpp"
#include "nanomrac/lab/v1/lab.grpc.pb.h"

namespace nanomrac::cli::labcli {

namespace v1 = ::nanomrac::lab::v1;
namespace hv1 = ::grpc::health::v1;

struct Failure {
  int code;
  std::string message;
};

inline std::string env(const char* name) {
  const char* v = std::getenv(name);
  return v ? v : "";
}

inline std::string read_file(const std::string& what, const std::string& path) {
  std::error_code ec;
  if (std::filesystem::is_directory(path, ec)) throw Failure{2, what + " " + path + ": is a directory, not a file"};
  std::ifstream f(path);
  if (!f) throw Failure{2, what + " " + path + ": cannot read the file"};
  std::stringstream ss;
  ss << f.rdbuf();
  return ss.str();
}

inline int exit_code(grpc::StatusCode c) {
  switch (c) {
    case grpc::StatusCode::INVALID_ARGUMENT:
    case grpc::StatusCode::OUT_OF_RANGE: return 2;
    case grpc::StatusCode::FAILED_PRECONDITION:
    case grpc::StatusCode::PERMISSION_DENIED:
    case grpc::StatusCode::UNAUTHENTICATED:
    case grpc::StatusCode::NOT_FOUND:
    case grpc::StatusCode::ALREADY_EXISTS:
    case grpc::StatusCode::ABORTED: return 4;
    case grpc::StatusCode::UNAVAILABLE:
    case grpc::StatusCode::DEADLINE_EXCEEDED: return 5;
    default: return 1;
  }
}

inline const char* code_name(grpc::StatusCode c) { return lab::status_code_name(static_cast<int>(c)); }

inline std::string json_of(const google::protobuf::Message& m) {
  std::string s;
  google::protobuf::util::JsonPrintOptions o;
  o.add_whitespace = true;
  o.preserve_proto_field_names = true;
  o.always_print_primitive_fields = true;
  (void)google::protobuf::util::MessageToJsonString(m, &s, o);
  return s;
}

inline std::string request_id() { return lab::random_hex_id(); }

inline const char* state_name(v1::NodeState s) {
  switch (s) {
    case v1::NODE_STATE_UNCONFIGURED: return "unconfigured";
    case v1::NODE_STATE_INACTIVE: return "inactive";
    case v1::NODE_STATE_ACTIVE: return "active";
    case v1::NODE_STATE_FAULT: return "fault";
    case v1::NODE_STATE_FINALIZED: return "finalized";
    default: return "unknown";
  }
}

inline const char* end_name(v1::RunEnd e) {
  switch (e) {
    case v1::RUN_END_COMPLETED: return "completed";
    case v1::RUN_END_STOPPED: return "stopped";
    case v1::RUN_END_FAULT: return "fault";
    case v1::RUN_END_ABORTED: return "aborted";
    case v1::RUN_END_LOST: return "lost";
    default: return "running";
  }
}

class Client {
 public:
  explicit Client(const LabCommand& c) : c_(c) {
    const std::string server = !c.server.empty() ? c.server : !env("NANOMRAC_SERVER").empty() ? env("NANOMRAC_SERVER")
                                                                                                : "127.0.0.1:50051";
    const std::string token_file = !c.token_file.empty() ? c.token_file : env("NANOMRAC_TOKEN_FILE");
    if (token_file.empty()) throw Failure{2, "no token: --token-file FILE or NANOMRAC_TOKEN_FILE"};
    token_ = read_file("--token-file", token_file);
    while (!token_.empty() && (token_.back() == '\n' || token_.back() == '\r' || token_.back() == ' ')) token_.pop_back();
    std::shared_ptr<grpc::ChannelCredentials> creds;
    if (c.insecure) {
      creds = grpc::InsecureChannelCredentials();
    } else {
      grpc::SslCredentialsOptions o;
      const std::string ca = !c.ca.empty() ? c.ca : env("NANOMRAC_CA");
      if (!ca.empty()) o.pem_root_certs = read_file("--ca", ca);
      if (!c.client_cert.empty()) o.pem_cert_chain = read_file("--client-cert", c.client_cert);
      if (!c.client_key.empty()) o.pem_private_key = read_file("--client-key", c.client_key);
      creds = grpc::SslCredentials(o);
    }
    channel_ = grpc::CreateChannel(server, creds);
    stub_ = v1::Lab::NewStub(channel_);
    health_ = hv1::Health::NewStub(channel_);
    server_ = server;
  }
  void prepare(grpc::ClientContext& ctx, double timeout_s = -1) const {
    ctx.AddMetadata("authorization", "Bearer " + token_);
    const double t = timeout_s < 0 ? c_.timeout_s : timeout_s;
    if (t > 0)
      ctx.set_deadline(std::chrono::system_clock::now() +
                       std::chrono::duration_cast<std::chrono::system_clock::duration>(std::chrono::duration<double>(t)));
  }
  template <typename Req, typename Resp, typename Fn>
  Resp call(const char* what, Fn fn, const Req& req, double timeout_s = -1) const {
    grpc::ClientContext ctx;
    prepare(ctx, timeout_s);
    Resp resp;
    const grpc::Status st = (stub_.get()->*fn)(&ctx, req, &resp);
    if (!st.ok())
      throw Failure{exit_code(st.error_code()),
                    std::string(what) + ": " + code_name(st.error_code()) + ": " + st.error_message()};
    return resp;
  }
  v1::Lab::Stub& stub() { return *stub_; }
  hv1::Health::Stub& health() { return *health_; }
  const std::string& server() const { return server_; }

 private:
  const LabCommand& c_;
  std::string token_, server_;
  std::shared_ptr<grpc::Channel> channel_;
  std::unique_ptr<v1::Lab::Stub> stub_;
  std::unique_ptr<hv1::Health::Stub> health_;
};

inline v1::ConfigSource source_of(const std::string& path) {
  v1::ConfigSource s;
  s.set_yaml(read_file("config", path));
  return s;
}

// lab_command.cpp: a run's view, its exit code (3: fault, aborted, lost), its wait (with
// progress; --wait-timeout), and its start (StartRun with --request-id or a fresh one).
void print_run(std::ostream& out, const v1::Run& r);
int run_exit(const v1::Run& r);
v1::Run wait_run(Client& cl, const LabCommand& c, const std::string& name, std::ostream& err);
/// With the gateway preset (--preset not a built-in one) and the notes' flags of `c`.
v1::Run start_run(Client& cl, const LabCommand& c, const v1::RunSpec& spec);
/// The spec of --config FILE, a built-in --preset and the flags of add_spec_flags given on `sub`.
v1::RunSpec spec_of(const LabCommand& c, CLI::App* sub);
void add_spec_flags(CLI::App* sub, LabCommand& c);

// lab_stage.cpp: scan, move, wave
int stage_scan(Client& cl, const LabCommand& c, std::ostream& out, std::ostream& err);
int stage_move(Client& cl, const LabCommand& c, std::ostream& out, std::ostream& err);
int stage_wave(Client& cl, const LabCommand& c, std::ostream& out, std::ostream& err);
int stage_ident(Client& cl, const LabCommand& c, std::ostream& out, std::ostream& err);

// lab_book.cpp: the run book (docs/runs.md) — experiment presets, run notes, the run list
// and its filters.
/// payload-step | stationary-1 | stationary-2 | stationary-3 (RunSpec.preset).
bool builtin_preset(const std::string& name);
/// NAME or presets/NAME -> presets/NAME.
std::string preset_ref(const std::string& name);
/// The run's notes from --sample, --operator, --notes, --tag.
v1::RunNotes notes_of(const LabCommand& c);
/// The notes' flags of a command that starts runs.
void add_notes_flags(CLI::App* sub, LabCommand& c);
/// `preset create|update|show|list|delete`, `run notes`, `run list` (filters); the flags.
void add_book_commands(CLI::App* lab, CLI::App* run, LabCommand& c);
/// The command of those parsed, run (-1: none of them parsed).
int book_command(Client& cl, const LabCommand& c, std::ostream& out, std::ostream& err);
/// --since/--until: UTC "2026-12-25", "2026-12-25T10:30[:00]" (or with a space), or an age
/// ("90s", "30m", "2h", "7d": that long before `now_ms`); unix ms. Throws Failure{2} naming the flag.
std::int64_t parse_when(const std::string& text, const std::string& flag, std::int64_t now_ms);
/// A run's times, preset and notes (run show).
void print_notes(std::ostream& out, const v1::Run& r);
/// A run in one line (run list).
void print_run_line(std::ostream& out, const v1::Run& r);

// lab_streams.cpp
/// A run's sampling rate (Run.fs; Failure 5 when the gateway has none) and its samples at that
/// rate (0: until stopped, or not known): a stream's time axis and progress, one GetRun.
struct RunTiming {
  double fs;
  std::uint64_t samples;
};
RunTiming run_timing(Client& cl, std::uint64_t run_id);
int samples_csv(Client& cl, const LabCommand& c, std::ostream& out, std::ostream& err);
int estimates_csv(Client& cl, const LabCommand& c, std::ostream& out);
int watch(Client& cl, const LabCommand& c, std::ostream& out);
int download(Client& cl, const LabCommand& c, std::ostream& out);

}  // namespace nanomrac::cli::labcli
