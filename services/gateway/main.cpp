// mrac-gateway: the gRPC lab API (nanomrac.lab.v1) for remote lab clients, on top of the
// DDS services (lab_service.hpp, stage_link.hpp). TLS by default (server certificate and
// key from files; --client-ca for mutual TLS); plaintext only with --insecure on a
// loopback address. Bearer tokens with roles from a hashed token file (auth.hpp).
// --recordings: the directory mrac-recorder writes (shared), for the recording calls. Serves
// grpc.health.v1 (SERVING only while the loop is reachable) and server reflection.
// docs/gateway.md.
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
#include "service_main.hpp"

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

}  // namespace

int main(int argc, char** argv) {
  using namespace nanomrac;
  CLI::App app{"mrac-gateway — the gRPC lab API of a nanomrac stage (configuration, design, runs, live data)"};
  services::CommonArgs args;
  services::add_common(app, args);
  std::string listen = "127.0.0.1:50051", cert, key, client_ca, tokens_path, port_file, recordings;
  bool insecure = false;
  int max_message = 4 * 1024 * 1024;
  app.add_option("--listen", listen, "address:port to serve on (port 0: any free one)")->capture_default_str();
  app.add_option("--tls-cert", cert, "server certificate chain (PEM)");
  app.add_option("--tls-key", key, "server private key (PEM)");
  app.add_option("--client-ca", client_ca, "CA (PEM) for client certificates: mutual TLS, a client certificate is required");
  app.add_flag("--insecure", insecure, "plaintext (refused unless --listen is a loopback address)");
  app.add_option("--tokens", tokens_path, "token file: lines '<name> <viewer|operator|admin> sha256:<hex>' (mode 600)")
      ->required();
  app.add_option("--max-message-bytes", max_message, "largest request accepted")->capture_default_str()
      ->check(CLI::Range(1024, 64 * 1024 * 1024));
  app.add_option("--port-file", port_file, "write the port bound to this file once serving");
  gateway::ServiceLimits limits;
  int lockout_s = 60, window_s = 60;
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
  app.add_option("--recordings", recordings,
                 "mrac-recorder's directory (shared with it): ListRecordings, GetRecording, DownloadRecording");
  if (const int rc = services::parse(app, argc, argv); rc >= 0) return rc;
  services::supervise("mrac-gateway", services::supervision_wanted(args.no_supervise));
  config::ServiceConfig cfg;
  if (!services::load(args, cfg, "mrac-gateway")) return 2;

  std::shared_ptr<grpc::ServerCredentials> creds;
  gateway::TokenStore tokens;
  std::size_t token_count = 0;
  try {
    tokens = gateway::TokenStore::load(tokens_path);
    token_count = tokens.size();
    creds = credentials(insecure, listen, cert, key, client_ca);
  } catch (const std::invalid_argument& e) {
    spdlog::error("mrac-gateway: {}", e.what());
    return 2;
  }
  services::install_signal_handlers();
  try {
    nanomrac::dds::Participant part(cfg.dds.domain, "mrac-gateway", cfg.dds.participant_profile());
    // Polled by the service's stream pump (one thread for the streams and the status poll).
    gateway::StageLink link(part, "mrac-gateway/" + std::to_string(::getpid()), /*own_poller=*/false);
    if (!recordings.empty() && !std::filesystem::is_directory(recordings))
      spdlog::warn("mrac-gateway: --recordings {} is not a directory (yet): no recordings listed until the recorder "
                   "creates it",
                   recordings);
    limits.auth.window = std::chrono::seconds(window_s);
    limits.auth.lockout = std::chrono::seconds(lockout_s);
    gateway::LabService service(link, std::move(tokens), limits, recordings);

    grpc::EnableDefaultHealthCheckService(true);
    grpc::reflection::InitProtoReflectionServerBuilderPlugin();
    grpc::ServerBuilder b;
    int port = 0;
    b.AddListeningPort(listen, creds, &port);
    b.RegisterService(&service);
    b.SetMaxReceiveMessageSize(max_message);
    b.SetMaxSendMessageSize(16 * 1024 * 1024);
    std::unique_ptr<grpc::Server> server = b.BuildAndStart();
    if (!server || port == 0) {
      spdlog::error("mrac-gateway: cannot serve on {} (address in use or invalid?)", listen);
      return 1;
    }
    if (!port_file.empty()) {
      std::ofstream(port_file + ".tmp") << port << "\n";
      std::rename((port_file + ".tmp").c_str(), port_file.c_str());
    }
    spdlog::info("mrac-gateway: domain {}, serving nanomrac.lab.v1 on {} (port {}, {}), {} tokens", part.domain(),
                 listen, port, insecure ? "plaintext" : client_ca.empty() ? "TLS" : "mutual TLS", token_count);
    auto* health = server->GetHealthCheckService();
    bool serving = false;
    health->SetServingStatus(false);
    // While not serving, why is said every 10 s (a secured pair that never authenticates
    // shows here as "no status from mrac-loop", docs/security.md).
    auto said_why = std::chrono::steady_clock::now();
    while (!services::g_stop.load()) {
      // Serving: the loop is reachable and the mirror has what it reports (configuration, run).
      const auto snap = link.snapshot();
      const bool now = snap.loop_reachable && snap.complete;
      if (now != serving) {
        health->SetServingStatus(now);
        health->SetServingStatus("nanomrac.lab.v1.Lab", now);
        spdlog::info("mrac-gateway: the loop is {}: health {}{}", now ? "reachable" : "not reachable",
                     now ? "SERVING" : "NOT_SERVING", now ? "" : ": " + snap.not_serving);
        serving = now;
        said_why = std::chrono::steady_clock::now();
      } else if (!now && std::chrono::steady_clock::now() - said_why > std::chrono::seconds(10)) {
        spdlog::info("mrac-gateway: health NOT_SERVING: {}", snap.not_serving);
        said_why = std::chrono::steady_clock::now();
      }
      std::this_thread::sleep_for(std::chrono::milliseconds(100));
    }
    spdlog::info("mrac-gateway: shutting down");
    service.stop();
    health->Shutdown();
    server->Shutdown(std::chrono::system_clock::now() + std::chrono::seconds(2));
    server->Wait();
    return 0;
  } catch (const std::exception& e) {
    spdlog::error("mrac-gateway: {}", e.what());
    return 1;
  }
}
