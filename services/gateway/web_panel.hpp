#pragma once
// The web panel of mrac-gateway (issue 23, docs/web.md): a live view of the stage in a
// browser, served by the gateway itself over HTTPS with the gateway's certificate, on the
// gateway's tokens and roles.
//
//   GET  /login            the login page (the only page without a session): a token typed in
//   POST /api/login        {"token": ...} -> a session cookie (HttpOnly, Secure, SameSite=Strict;
//                          its id random, not the token: tokens never in a URL or a cookie)
//   GET  /                 the panel; /assets/* its script and style (embedded at build time)
//   POST /api/v1/{Method}  any unary call of nanomrac.lab.v1.Lab, its request and reply as
//                          protobuf JSON: made in-process with the session's token, so that
//                          every rule of the gRPC API holds as it is (roles, the lease, every
//                          bad-input check, the audit); its status as an HTTP status and
//                          {"code", "message"}
//   GET  /api/recordings/{name}  a recording's bytes (DownloadRecording, in-process)
//   WS   /ws/live          the live data: every 5 ms block of samples as its min/max envelope
//                          (envelope.hpp), the estimates, and the stage's status (GetStatus)
//                          five times a second
// Every request but /login needs a session (or an `Authorization: Bearer` header); a POST also
// a `X-Requested-With: nanomrac` header (cross-site requests cannot send it) and a WebSocket an
// Origin of this host. A client's live data is read from the gateway's own fan-out
// (stage_link.hpp) into a bounded queue of its own: a slow browser loses blocks, counted and
// shown, and never slows the loop, the gateway's streams or another browser. No DDS or gRPC
// headers leak from here into the rest of the gateway beyond lab_service.hpp's.
#include <cstdint>
#include <memory>
#include <string>

#include <grpcpp/channel.h>

namespace nanomrac::gateway {

class LabService;
class StageLink;

struct WebOptions {
  std::string listen;        // address:port (port 0: any free one)
  std::string cert, key;     // the gateway's certificate chain and key (PEM files)
  int max_clients = 32;      // live connections at once; more are refused (503)
  std::size_t queue_blocks = 2000;  // a live client's queue (10 s of one axis's blocks)
  int session_hours = 8;
  // The Foxglove WebSocket at /foxglove (foxglove.hpp): on its own DDS participant.
  bool foxglove = false;
  int domain = 0;
  std::string participant_profile;
};

class WebPanel {
 public:
  /// Serves at once; throws std::runtime_error naming the listen address or the TLS files.
  /// `api`: an in-process channel to the gateway's gRPC server (grpc::Server::InProcessChannel).
  WebPanel(StageLink& link, LabService& service, std::shared_ptr<grpc::Channel> api, WebOptions o);
  ~WebPanel();
  WebPanel(const WebPanel&) = delete;
  WebPanel& operator=(const WebPanel&) = delete;
  /// The port bound.
  [[nodiscard]] int port() const;

  struct Impl;

 private:
  std::unique_ptr<Impl> impl_;
};

}  // namespace nanomrac::gateway
