#pragma once
// An HTTPS and WebSocket server (the web panel's transport: web_panel.hpp), on websocketpp and
// standalone asio with OpenSSL (Debian's; TLS 1.2 at least, the gateway's certificate). HTTP
// requests are answered on a pool of worker threads (a handler may wait on an in-process gRPC
// call without holding up the network thread); a WebSocket is accepted or refused by a handler
// that sees the upgrade request, and written to from any thread through send(), which never
// blocks: beyond `max_buffered` bytes not yet sent to a client, a frame is dropped and counted.
// websocketpp 0.8 is C++17 code: its headers stay in web_server.cpp (compiled as C++17), this
// header is plain C++17 too.
#include <cstdint>
#include <functional>
#include <map>
#include <memory>
#include <string>
#include <vector>

namespace nanomrac::gateway {

struct HttpRequest {
  std::string method, path, query, body;
  std::map<std::string, std::string> headers;  // names in lower case
  std::string peer;                            // "ipv4:1.2.3.4:5678" (gRPC's form)
  [[nodiscard]] std::string header(const std::string& lower_name) const {
    const auto it = headers.find(lower_name);
    return it == headers.end() ? std::string() : it->second;
  }
};

struct HttpResponse {
  int status = 200;
  std::string content_type = "application/json";
  std::vector<std::pair<std::string, std::string>> headers;
  std::string body;
};

class HttpsServer {
 public:
  using Id = std::uint64_t;  // a WebSocket connection
  struct Handlers {
    std::function<HttpResponse(const HttpRequest&)> http;
    /// The upgrade request of a WebSocket: true accepts it (the connection is then `id`), with
    /// `subprotocol` (one the client offered, in Sec-WebSocket-Protocol) if set.
    std::function<bool(Id id, const HttpRequest&, std::string& subprotocol)> ws_open;
    /// The connection is open (after the handshake): send() may be called from now on.
    std::function<void(Id id)> ws_ready;
    std::function<void(Id id, const std::string& text)> ws_message;
    std::function<void(Id id)> ws_close;  // once per accepted connection, after which send(id) is false
  };
  struct Options {
    std::string address = "127.0.0.1";
    int port = 0;  // 0: any free one
    std::string cert, key;  // PEM files
    int workers = 8;        // HTTP handlers at once
    std::size_t max_body = 1 << 20;
    std::size_t max_buffered = 4 << 20;  // a WebSocket's bytes not yet sent, beyond which frames drop
  };
  /// Listens at once; throws std::runtime_error naming the address or the TLS files.
  HttpsServer(Options o, Handlers h);
  ~HttpsServer();
  HttpsServer(const HttpsServer&) = delete;
  HttpsServer& operator=(const HttpsServer&) = delete;
  [[nodiscard]] int port() const;
  /// A text frame to WebSocket `id`; false when it is not open or the frame was dropped (its
  /// backlog over max_buffered): the caller counts what it lost.
  bool send(Id id, const std::string& text);
  /// A binary frame (the same rules).
  bool send_binary(Id id, const std::string& bytes);

  struct Impl;

 private:
  std::unique_ptr<Impl> impl_;
};

}  // namespace nanomrac::gateway
