// C++17 (websocketpp 0.8's headers are not C++20): see web_server.hpp.
#define ASIO_STANDALONE
#include "web_server.hpp"

#include <atomic>
#include <condition_variable>
#include <deque>
#include <mutex>
#include <stdexcept>
#include <thread>

#include <websocketpp/config/asio.hpp>
#include <websocketpp/server.hpp>

namespace nanomrac::gateway {

namespace {
using Server = websocketpp::server<websocketpp::config::asio_tls>;
using Hdl = websocketpp::connection_hdl;
}  // namespace

struct HttpsServer::Impl {
  Options opt;
  Handlers h;
  Server srv;
  std::shared_ptr<asio::ssl::context> tls;
  std::vector<std::thread> net;
  int bound = 0;

  std::mutex qm;
  std::condition_variable qcv;
  std::deque<std::function<void()>> jobs;
  bool stopping = false;
  std::vector<std::thread> workers;

  mutable std::mutex wm;
  std::map<Hdl, Id, std::owner_less<Hdl>> ids;
  std::map<Id, Hdl> conns;
  std::atomic<Id> next{1};

  HttpRequest request_of(const Server::connection_ptr& con) {
    HttpRequest r;
    const auto& q = con->get_request();
    r.method = q.get_method();
    const std::string uri = q.get_uri();
    const std::size_t qm_at = uri.find('?');
    r.path = uri.substr(0, qm_at);
    if (qm_at != std::string::npos) r.query = uri.substr(qm_at + 1);
    r.body = q.get_body();
    for (const auto& [k, v] : q.get_headers()) {
      std::string lower = k;
      for (char& c : lower) c = static_cast<char>(std::tolower(static_cast<unsigned char>(c)));
      r.headers[lower] = v;
    }
    asio::error_code ec;
    const auto ep = con->get_raw_socket().lowest_layer().remote_endpoint(ec);
    if (!ec) {
      const auto a = ep.address();
      const bool v4 = a.is_v4() || (a.is_v6() && a.to_v6().is_v4_mapped());
      const std::string text = a.is_v6() && a.to_v6().is_v4_mapped() ? a.to_v6().to_v4().to_string() : a.to_string();
      r.peer = (v4 ? "ipv4:" + text : "ipv6:[" + text + "]") + ":" + std::to_string(ep.port());
    }
    return r;
  }

  void work() {
    for (;;) {
      std::function<void()> job;
      {
        std::unique_lock lk(qm);
        qcv.wait(lk, [&] { return stopping || !jobs.empty(); });
        if (jobs.empty()) return;
        job = std::move(jobs.front());
        jobs.pop_front();
      }
      job();
    }
  }

  bool send(Id id, const std::string& data, bool binary);
  Id forget(Hdl hdl) {
    std::lock_guard lk(wm);
    const auto it = ids.find(hdl);
    if (it == ids.end()) return 0;
    const Id id = it->second;
    ids.erase(it);
    conns.erase(id);
    return id;
  }
};

HttpsServer::HttpsServer(Options o, Handlers h) : impl_(std::make_unique<Impl>()) {
  Impl& m = *impl_;
  m.opt = std::move(o);
  m.h = std::move(h);
  try {
    m.tls = std::make_shared<asio::ssl::context>(asio::ssl::context::tls_server);
    m.tls->set_options(asio::ssl::context::default_workarounds | asio::ssl::context::no_sslv2 |
                       asio::ssl::context::no_sslv3 | asio::ssl::context::no_tlsv1 | asio::ssl::context::no_tlsv1_1 |
                       asio::ssl::context::single_dh_use);
    m.tls->use_certificate_chain_file(m.opt.cert);
    m.tls->use_private_key_file(m.opt.key, asio::ssl::context::pem);
  } catch (const std::exception& e) {
    throw std::runtime_error("the certificate " + m.opt.cert + " and key " + m.opt.key + " cannot be used for TLS: " + e.what());
  }
  m.srv.clear_access_channels(websocketpp::log::alevel::all);
  m.srv.clear_error_channels(websocketpp::log::elevel::all);
  m.srv.set_error_channels(websocketpp::log::elevel::fatal);
  m.srv.init_asio();
  m.srv.set_reuse_addr(true);
  m.srv.set_max_http_body_size(m.opt.max_body);
  m.srv.set_tls_init_handler([&m](Hdl) { return m.tls; });
  m.srv.set_http_handler([&m](Hdl hdl) {
    Server::connection_ptr con = m.srv.get_con_from_hdl(hdl);
    HttpRequest r = m.request_of(con);
    con->defer_http_response();
    std::lock_guard lk(m.qm);
    m.jobs.push_back([&m, con, r = std::move(r)] {
      HttpResponse resp;
      try {
        resp = m.h.http(r);
      } catch (const std::exception& e) {
        resp.status = 500;
        resp.body = std::string("{\"code\":\"INTERNAL\",\"message\":\"") + "the request failed\"}";
      }
      con->set_status(static_cast<websocketpp::http::status_code::value>(resp.status));
      con->replace_header("Content-Type", resp.content_type);
      for (const auto& [k, v] : resp.headers) con->append_header(k, v);
      con->set_body(std::move(resp.body));
      asio::error_code ec;
      con->send_http_response(ec);
    });
    m.qcv.notify_one();
  });
  m.srv.set_validate_handler([&m](Hdl hdl) {
    Server::connection_ptr con = m.srv.get_con_from_hdl(hdl);
    const HttpRequest r = m.request_of(con);
    const Id id = m.next.fetch_add(1);
    {
      std::lock_guard lk(m.wm);
      m.ids[hdl] = id;
      m.conns[id] = hdl;
    }
    std::string sub;
    if (m.h.ws_open(id, r, sub)) {
      if (!sub.empty()) {
        asio::error_code sec;
        con->select_subprotocol(sub, sec);
        if (sec) {
          m.forget(hdl);
          m.h.ws_close(id);
          return false;
        }
      }
      return true;
    }
    m.forget(hdl);
    con->set_status(websocketpp::http::status_code::forbidden);
    return false;
  });
  m.srv.set_open_handler([&m](Hdl hdl) {
    Id id = 0;
    {
      std::lock_guard lk(m.wm);
      const auto it = m.ids.find(hdl);
      if (it != m.ids.end()) id = it->second;
    }
    if (id != 0 && m.h.ws_ready) m.h.ws_ready(id);
  });
  m.srv.set_message_handler([&m](Hdl hdl, Server::message_ptr msg) {
    Id id = 0;
    {
      std::lock_guard lk(m.wm);
      const auto it = m.ids.find(hdl);
      if (it != m.ids.end()) id = it->second;
    }
    if (id != 0 && msg->get_opcode() == websocketpp::frame::opcode::text) m.h.ws_message(id, msg->get_payload());
  });
  const auto closed = [&m](Hdl hdl) {
    if (const Id id = m.forget(hdl); id != 0) m.h.ws_close(id);
  };
  m.srv.set_close_handler(closed);
  m.srv.set_fail_handler(closed);
  asio::error_code ec;
  const auto address = asio::ip::make_address(m.opt.address, ec);
  if (ec) throw std::runtime_error("'" + m.opt.address + "' is not an IP address");
  m.srv.listen(asio::ip::tcp::endpoint(address, static_cast<unsigned short>(m.opt.port)), ec);
  if (ec) throw std::runtime_error("cannot listen on " + m.opt.address + ":" + std::to_string(m.opt.port) + ": " + ec.message());
  m.bound = m.srv.get_local_endpoint(ec).port();
  m.srv.start_accept(ec);
  if (ec) throw std::runtime_error("cannot accept on " + m.opt.address + ": " + ec.message());
  for (int i = 0; i < std::max(1, m.opt.workers); ++i) m.workers.emplace_back([&m] { m.work(); });
  for (int i = 0; i < 2; ++i) m.net.emplace_back([&m] { m.srv.run(); });
}

HttpsServer::~HttpsServer() {
  Impl& m = *impl_;
  asio::error_code ec;
  m.srv.stop_listening(ec);
  std::vector<Hdl> open;
  {
    std::lock_guard lk(m.wm);
    for (const auto& [id, hdl] : m.conns) open.push_back(hdl);
  }
  for (const Hdl& hdl : open) m.srv.close(hdl, websocketpp::close::status::going_away, "the gateway stops", ec);
  {
    std::lock_guard lk(m.qm);
    m.stopping = true;
  }
  m.qcv.notify_all();
  for (auto& t : m.workers) t.join();
  m.srv.stop();
  for (auto& t : m.net) t.join();
  // Connections the stop cut short: told closed (their owners' threads end).
  std::vector<Id> left;
  {
    std::lock_guard lk(m.wm);
    for (const auto& [id, hdl] : m.conns) left.push_back(id);
    m.conns.clear();
    m.ids.clear();
  }
  for (const Id id : left) m.h.ws_close(id);
}

int HttpsServer::port() const { return impl_->bound; }

bool HttpsServer::send(Id id, const std::string& text) { return impl_->send(id, text, false); }
bool HttpsServer::send_binary(Id id, const std::string& bytes) { return impl_->send(id, bytes, true); }

bool HttpsServer::Impl::send(Id id, const std::string& text, bool binary) {
  Impl& m = *this;  // as the constructor's handlers name it
  Hdl hdl;
  {
    std::lock_guard lk(m.wm);
    const auto it = m.conns.find(id);
    if (it == m.conns.end()) return false;
    hdl = it->second;
  }
  asio::error_code ec;
  Server::connection_ptr con = m.srv.get_con_from_hdl(hdl, ec);
  if (ec || !con || con->get_state() != websocketpp::session::state::open) return false;
  if (con->get_buffered_amount() > m.opt.max_buffered) return false;
  m.srv.send(hdl, text, binary ? websocketpp::frame::opcode::binary : websocketpp::frame::opcode::text, ec);
  return !ec;
}


}  // namespace nanomrac::gateway
