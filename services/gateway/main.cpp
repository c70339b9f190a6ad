// mrac-gateway: the gRPC lab API (nanomrac.lab.v1) for remote lab clients, on top of the
// DDS services (lab_service.hpp, stage_link.hpp). TLS by default (server certificate and
// key from files; --client-ca for mutual TLS); plaintext only with --insecure on a
// loopback address. Bearer tokens with roles from a hashed token file (auth.hpp).
// --recordings: the directory mrac-recorder writes (shared), for the recording calls. Serves
// grpc.health.v1 (SERVING only while the loop is reachable) and server reflection.
// --state-dir: the run book (presets, run notes, the runs seen; run_book.hpp), kept across restarts.
// A daemon as the others are (services/common/service_main.hpp: daemon_main), its node the
// gRPC server over the stage's mirror. docs/gateway.md.
#include <arpa/inet.h>
#include <netinet/in.h>

#include <filesystem>
#include <fstream>
#include <sstream>
#include <thread>

#include <grpcpp/ext/proto_server_reflection_plugin.h>
#include <grpcpp/grpcpp.h>
#include <grpcpp/health_check_service_interface.h>

#include "dds/dds.hpp"
#include "lab_service.hpp"
#include "managed_node.hpp"
#include "service_main.hpp"
#include "web_panel.hpp"

namespace {

std::string read_file(const std::string& flag, const std::string& path) {
  std::ifstream f(path);
  if (!f) throw std::invalid_argument(flag + " " + path + ": cannot read the file");
  std::stringstream ss;
  ss << f.rdbuf();
  if (ss.str().empty()) throw std::invalid_argument(flag + " " + path + ": the file is empty");
  return ss.str();
}

// An address in 127.0.0.0/8 or ::1, parsed (not a prefix: "127.example.invalid" is not one).
bool loopback(const std::string& addr) {
  const auto colon = addr.rfind(':');
  if (colon == std::string::npos) return false;
  std::string host = addr.substr(0, colon);
  if (host.rfind("ipv4:", 0) == 0) host = host.substr(5);
  if (host == "localhost") return true;
  in_addr a4{};
  if (inet_pton(AF_INET, host.c_str(), &a4) == 1) return (ntohl(a4.s_addr) >> 24) == 127;
  if (host.size() > 2 && host.front() == '[' && host.back() == ']') {
    in6_addr a6{};
    return inet_pton(AF_INET6, host.substr(1, host.size() - 2).c_str(), &a6) == 1 && IN6_IS_ADDR_LOOPBACK(&a6);
  }
  return false;
}

/// TLS (mutual with a client CA) or, only on a loopback address, plaintext. Throws
/// std::invalid_argument naming the flag that is wrong.
std::shared_ptr<grpc::ServerCredentials> credentials(bool insecure, const std::string& listen, const std::string& cert,
                                                     const std::string& key, const std::string& client_ca) {
  if (insecure) {
    if (!cert.empty() || !key.empty()) throw std::invalid_argument("--insecure and --tls-cert/--tls-key: choose one");
    if (!loopback(listen))
      throw std::invalid_argument("--insecure with --listen " + listen +
                                  ": plaintext is allowed only on a loopback address (127.0.0.0/8, ::1); use TLS");
    return grpc::InsecureServerCredentials();
  }
  if (cert.empty() || key.empty())
    throw std::invalid_argument("TLS needs --tls-cert and --tls-key (deploy/make_certs.sh makes a local CA and "
                                "certificates); --insecure for plaintext on loopback");
  grpc::SslServerCredentialsOptions o(client_ca.empty() ? GRPC_SSL_DONT_REQUEST_CLIENT_CERTIFICATE
                                                        : GRPC_SSL_REQUEST_AND_REQUIRE_CLIENT_CERTIFICATE_AND_VERIFY);
  o.pem_key_cert_pairs.push_back({read_file("--tls-key", key), read_file("--tls-cert", cert)});
  if (!client_ca.empty()) o.pem_root_certs = read_file("--client-ca", client_ca);
  return grpc::SslServerCredentials(o);
}

/// The gateway's flags, and what check() made of them before the participant exists (a
/// bad token file or TLS setting exits 2 naming the flag, as a bad key does).
struct Options {
  std::string listen = "127.0.0.1:50051", cert, key, client_ca, tokens_path, port_file, recordings, state_dir;
  std::string web_listen, web_port_file;  // the web panel (web_panel.hpp): off unless given
  bool foxglove = false;                  // its Foxglove WebSocket (foxglove.hpp)
  std::string participant_profile;        // the daemon's (the Foxglove bridge's participant too)
  bool insecure = false;
  int max_message = 4 * 1024 * 1024;
  int lockout_s = 60, window_s = 60;
  int listener_priority = 10;  // the live data's hand-off (StageLink): ahead of the time-shared threads
  nanomrac::gateway::ServiceLimits limits;
  std::shared_ptr<grpc::ServerCredentials> creds;
  nanomrac::gateway::TokenStore tokens;
  std::size_t token_count = 0;

  void add(CLI::App& app) {
    app.add_option("--listen", listen, "address:port to serve on (port 0: any free one)")->capture_default_str();
    app.add_option("--tls-cert", cert, "server certificate chain (PEM)");
    app.add_option("--tls-key", key, "server private key (PEM)");
    app.add_option("--client-ca", client_ca,
                   "CA (PEM) for client certificates: mutual TLS, a client certificate is required");
    app.add_flag("--insecure", insecure, "plaintext (refused unless --listen is a loopback address)");
    app.add_option("--tokens", tokens_path, "token file: lines '<name> <viewer|operator|admin> sha256:<hex>' (mode 600)")
        ->required();
    app.add_option("--max-message-bytes", max_message, "largest request accepted")->capture_default_str()
        ->check(CLI::Range(1024, 64 * 1024 * 1024));
    app.add_option("--port-file", port_file, "write the port bound to this file once serving");
    app.add_option("--auth-failures", limits.auth.max_failures,
                   "failed authentications from one client host within --auth-window-s that lock it out")
        ->capture_default_str()
        ->check(CLI::Range(1, 10000));
    app.add_option("--auth-window-s", window_s, "the window failed authentications are counted in (s)")
        ->capture_default_str()
        ->check(CLI::Range(1, 86400));
    app.add_option("--auth-lockout-s", lockout_s, "how long a locked-out host is refused (s), a valid token too")
        ->capture_default_str()
        ->check(CLI::Range(1, 86400));
    app.add_option("--web-listen", web_listen,
                   "address:port of the web panel (HTTPS with --tls-cert/--tls-key; port 0: any free one); none: no panel");
    app.add_option("--web-port-file", web_port_file, "write the web panel's port to this file once serving");
    app.add_flag("--foxglove", foxglove,
                 "a Foxglove WebSocket (foxglove.websocket.v1) at /foxglove of the web panel's port: every topic, the "
                 "recordings' CDR bytes and OMG IDL schema");
    app.add_option("--recordings", recordings,
                   "mrac-recorder's directory (shared with it): ListRecordings, GetRecording, DownloadRecording");
    app.add_option("--listener-priority", listener_priority,
                   "SCHED_FIFO priority of the DDS threads that hand the live samples and estimates to the clients' "
                   "queues, below the loop's (loop.rt.priority); refused (not root, no CAP_SYS_NICE): nice -10 if "
                   "granted; 0: left as they are")
        ->capture_default_str()
        ->check(CLI::Range(0, 98));
    app.add_option("--state-dir", state_dir,
                   "the run book's directory: experiment presets, run notes and the runs seen, kept across restarts "
                   "(none: in memory only)");
  }
  void check() {
    tokens = nanomrac::gateway::TokenStore::load(tokens_path);
    token_count = tokens.size();
    creds = credentials(insecure, listen, cert, key, client_ca);
    if (foxglove && web_listen.empty())
      throw std::invalid_argument("--foxglove is served on the web panel's port: it needs --web-listen");
    if (!web_listen.empty() && (cert.empty() || key.empty()))
      throw std::invalid_argument("--web-listen " + web_listen +
                                  ": the web panel is served over HTTPS only: it needs --tls-cert and --tls-key");
    limits.auth.window = std::chrono::seconds(window_s);
    limits.auth.lockout = std::chrono::seconds(lockout_s);
  }
};

/// The gateway as a daemon's node: the gRPC server over the stage's mirror (StageLink),
/// its health SERVING only while the loop is reachable and the mirror complete. State:
/// active while serving, inactive (with why) otherwise.
// A managed node as the others are (services/common/managed_node.hpp): inactive while it
// cannot serve (the reason why), active while it serves, finalized when it shuts down; its
// NodeStatus ("mrac-gateway") on nanomrac/node/status on every change and every second.
class GatewayNode : public nanomrac::services::ManagedNode {
 public:
  GatewayNode(nanomrac::dds::Participant& part, Options& o)
      : ManagedNode("mrac-gateway", nanomrac::msg::STATE_INACTIVE, "starting", std::chrono::seconds(1)),
        status_(part, nanomrac::dds::topics::kNodeStatus),
        // Polled by the service's stream pump (one thread for the streams and the status poll).
        link_(part, "mrac-gateway/" + std::to_string(::getpid()), /*own_poller=*/false, o.listener_priority),
        service_(link_, std::move(o.tokens), o.limits, o.recordings, o.state_dir) {
    if (!o.recordings.empty() && !std::filesystem::is_directory(o.recordings))
      spdlog::warn("mrac-gateway: --recordings {} is not a directory (yet): no recordings listed until the recorder "
                   "creates it",
                   o.recordings);
    grpc::EnableDefaultHealthCheckService(true);
    grpc::reflection::InitProtoReflectionServerBuilderPlugin();
    grpc::ServerBuilder b;
    int port = 0;
    b.AddListeningPort(o.listen, o.creds, &port);
    b.RegisterService(&service_);
    b.SetMaxReceiveMessageSize(o.max_message);
    b.SetMaxSendMessageSize(16 * 1024 * 1024);
    server_ = b.BuildAndStart();
    if (!server_ || port == 0) throw std::runtime_error("cannot serve on " + o.listen + " (address in use or invalid?)");
    if (!o.port_file.empty()) {
      std::ofstream(o.port_file + ".tmp") << port << "\n";
      std::rename((o.port_file + ".tmp").c_str(), o.port_file.c_str());
    }
    spdlog::info("mrac-gateway: domain {}, serving nanomrac.lab.v1 on {} (port {}, {}), {} tokens", part.domain(),
                 o.listen, port, o.insecure ? "plaintext" : o.client_ca.empty() ? "TLS" : "mutual TLS", o.token_count);
    if (!o.web_listen.empty()) {
      nanomrac::gateway::WebOptions w;
      w.listen = o.web_listen;
      w.cert = o.cert;
      w.key = o.key;
      w.foxglove = o.foxglove;
      w.domain = part.domain();
      w.participant_profile = o.participant_profile;
      grpc::ChannelArguments args;
      args.SetMaxReceiveMessageSize(16 * 1024 * 1024);
      web_ = std::make_unique<nanomrac::gateway::WebPanel>(link_, service_, server_->InProcessChannel(args), w);
      if (!o.web_port_file.empty()) {
        std::ofstream(o.web_port_file + ".tmp") << web_->port() << "\n";
        std::rename((o.web_port_file + ".tmp").c_str(), o.web_port_file.c_str());
      }
    }
    health_ = server_->GetHealthCheckService();
    health_->SetServingStatus(false);
    said_why_ = std::chrono::steady_clock::now();
  }

  void spin_once(std::chrono::milliseconds max_wait) {
    // Serving: the loop is reachable and the mirror has what it reports (configuration, run).
    const auto snap = link_.snapshot();
    const bool now = snap.loop_reachable && snap.complete;
    if (now != serving_) {
      health_->SetServingStatus(now);
      health_->SetServingStatus("nanomrac.lab.v1.Lab", now);
      spdlog::info("mrac-gateway: the loop is {}: health {}", now ? "reachable" : "not reachable",
                   now ? "SERVING" : "NOT_SERVING");
      serving_ = now;
      said_why_ = std::chrono::steady_clock::now();
      set_state(now ? nanomrac::msg::STATE_ACTIVE : nanomrac::msg::STATE_INACTIVE, now ? "serving" : snap.not_serving);
    } else if (!now && std::chrono::steady_clock::now() - said_why_ > std::chrono::seconds(10)) {
      // While not serving, why is said every 10 s (a secured pair that never authenticates
      // shows here as "no status from mrac-loop", docs/security.md).
      spdlog::info("mrac-gateway: health NOT_SERVING: {}", snap.not_serving);
      said_why_ = std::chrono::steady_clock::now();
    }
    if (!now) reason_ = snap.not_serving;  // the why kept current, published at the status period
    if (status_due()) publish_status();
    std::this_thread::sleep_for(max_wait);
  }
  void shutdown() {
    set_state(nanomrac::msg::STATE_FINALIZED, "shutting down");
    service_.stop();
    web_.reset();  // its live connections end; its in-process calls before the server's shutdown
    health_->Shutdown();
    server_->Shutdown(std::chrono::system_clock::now() + std::chrono::seconds(2));
    server_->Wait();
  }

 private:
  void publish_status() override {
    nanomrac::msg::NodeStatus st;
    st.node(name_);
    st.state(state_);
    st.reason(reason_.substr(0, 255));
    const auto snap = link_.snapshot();
    st.run_id(snap.loop.run_id());
    st.config_id(snap.loop.config_id());
    status_.write(st);
    status_sent();
  }

  nanomrac::dds::Writer<nanomrac::msg::NodeStatus> status_;
  nanomrac::gateway::StageLink link_;
  nanomrac::gateway::LabService service_;
  std::unique_ptr<grpc::Server> server_;
  std::unique_ptr<nanomrac::gateway::WebPanel> web_;
  grpc::HealthCheckServiceInterface* health_ = nullptr;
  bool serving_ = false;
  std::chrono::steady_clock::time_point said_why_;
};

}  // namespace

int main(int argc, char** argv) {
  using namespace nanomrac;
  Options o;
  services::Daemon d{"mrac-gateway",
                     "mrac-gateway — the gRPC lab API of a nanomrac stage (configuration, design, runs, live data)",
                     /*needs=*/{},  // no renewal: a restart would drop every client's stream (and move port 0)
                     [&](CLI::App& app) { o.add(app); },
                     [&](const config::ServiceConfig&) { o.check(); }};
  d.health_file = false;  // gRPC health (grpc.health.v1) is the gateway's
  return services::daemon_main(argc, argv, d, [&](nanomrac::dds::Participant& part, const config::ServiceConfig& cfg) {
    o.participant_profile = cfg.dds.participant_profile();
    return std::make_unique<GatewayNode>(part, o);
  });
}
