#include "auth.hpp"

#include <sys/stat.h>

#include <array>
#include <cstdio>
#include <fstream>
#include <regex>
#include <set>
#include <sstream>
#include <stdexcept>

#include <openssl/crypto.h>
#include <openssl/evp.h>

namespace nanomrac::gateway {

const char* to_string(Role r) noexcept {
  switch (r) {
    case Role::kViewer: return "viewer";
    case Role::kOperator: return "operator";
    case Role::kAdmin: return "admin";
  }
  return "?";
}

Role parse_role(const std::string& s) {
  if (s == "viewer") return Role::kViewer;
  if (s == "operator") return Role::kOperator;
  if (s == "admin") return Role::kAdmin;
  throw std::invalid_argument("role '" + s + "' is unknown (allowed: viewer, operator, admin)");
}

std::string sha256_hex(std::string_view data) {
  std::array<unsigned char, EVP_MAX_MD_SIZE> md{};
  unsigned int n = 0;
  if (EVP_Digest(data.data(), data.size(), md.data(), &n, EVP_sha256(), nullptr) != 1)
    throw std::runtime_error("SHA-256 failed (OpenSSL EVP_Digest)");
  static constexpr char kHex[] = "0123456789abcdef";
  std::string out(2 * n, '0');
  for (unsigned int i = 0; i < n; ++i) {
    out[2 * i] = kHex[md[i] >> 4];
    out[2 * i + 1] = kHex[md[i] & 0xf];
  }
  return out;
}

bool constant_time_equal(std::string_view a, std::string_view b) noexcept {
  if (a.size() != b.size()) return false;
  return CRYPTO_memcmp(a.data(), b.data(), a.size()) == 0;
}

TokenStore TokenStore::from_text(const std::string& text, const std::string& where) {
  static const std::regex kLine(R"(^\s*([A-Za-z0-9_.@-]{1,64})\s+(\S+)\s+sha256:([0-9a-f]{64})\s*$)");
  TokenStore s;
  std::set<std::string> names, digests;
  std::istringstream in(text);
  std::string line;
  for (int no = 1; std::getline(in, line); ++no) {
    const auto hash = line.find('#');
    const std::string body = hash == std::string::npos ? line : line.substr(0, hash);
    if (body.find_first_not_of(" \t\r") == std::string::npos) continue;
    std::smatch m;
    const std::string at = where + ":" + std::to_string(no);
    if (!std::regex_match(body, m, kLine))
      throw std::invalid_argument(at + ": expected '<name> <viewer|operator|admin> sha256:<64 hex digits>'");
    Entry e;
    e.who.name = m[1];
    try {
      e.who.role = parse_role(m[2]);
    } catch (const std::invalid_argument& err) {
      throw std::invalid_argument(at + ": " + err.what());
    }
    e.digest = m[3];
    if (!names.insert(e.who.name).second) throw std::invalid_argument(at + ": name '" + e.who.name + "' given twice");
    if (!digests.insert(e.digest).second)
      throw std::invalid_argument(at + ": the same token hash is given to two names");
    s.entries_.push_back(std::move(e));
  }
  if (s.entries_.empty()) throw std::invalid_argument(where + ": no tokens (every call would be refused)");
  return s;
}

TokenStore TokenStore::load(const std::string& path, bool allow_world_readable) {
  struct stat st{};
  if (::stat(path.c_str(), &st) != 0) throw std::invalid_argument("--tokens " + path + ": no such file");
  if (!allow_world_readable && (st.st_mode & (S_IRWXG | S_IRWXO)) != 0)
    throw std::invalid_argument("--tokens " + path + ": readable by group or others (mode " +
                                [&] {
                                  char b[8];
                                  std::snprintf(b, sizeof b, "%03o", st.st_mode & 0777);
                                  return std::string(b);
                                }() +
                                "); chmod 600 it");
  std::ifstream f(path);
  if (!f) throw std::invalid_argument("--tokens " + path + ": cannot read the file");
  std::stringstream ss;
  ss << f.rdbuf();
  return from_text(ss.str(), path);
}

std::optional<Identity> TokenStore::find(std::string_view token) const {
  if (token.empty()) return std::nullopt;
  const std::string digest = sha256_hex(token);
  const Entry* hit = nullptr;
  for (const auto& e : entries_)  // every entry, no early exit
    if (constant_time_equal(digest, e.digest)) hit = &e;
  if (!hit) return std::nullopt;
  return hit->who;
}

std::string_view bearer_token(std::string_view h) noexcept {
  constexpr std::string_view kPrefix = "Bearer ";
  if (h.size() <= kPrefix.size() || h.substr(0, kPrefix.size()) != kPrefix) return {};
  return h.substr(kPrefix.size());
}

std::string peer_host(std::string_view peer) {
  const auto colon = peer.rfind(':');
  const auto first = peer.find(':');
  if (colon == std::string_view::npos || colon == first) return std::string(peer);  // no port
  return std::string(peer.substr(0, colon));
}

void AuthGuard::prune(Clock::time_point now) {
  for (auto it = hosts_.begin(); it != hosts_.end();)
    if (now - it->second.last > p_.window && now >= it->second.locked_until) it = hosts_.erase(it);
    else ++it;
  while (hosts_.size() > p_.max_hosts) {
    auto oldest = hosts_.begin();
    for (auto it = hosts_.begin(); it != hosts_.end(); ++it)
      if (it->second.last < oldest->second.last) oldest = it;
    hosts_.erase(oldest);
  }
}

double AuthGuard::locked_for(const std::string& host, Clock::time_point now) {
  std::lock_guard lk(mu_);
  const auto it = hosts_.find(host);
  if (it == hosts_.end() || now >= it->second.locked_until) return 0.0;
  return std::chrono::duration<double>(it->second.locked_until - now).count();
}

AuthGuard::Failure AuthGuard::fail(const std::string& host, Clock::time_point now) {
  std::lock_guard lk(mu_);
  Host& h = hosts_[host];
  h.last = now;
  while (!h.failures.empty() && now - h.failures.front() > p_.window) h.failures.pop_front();
  h.failures.push_back(now);
  Failure f;
  f.count = static_cast<int>(h.failures.size());
  f.audit = f.count <= p_.audited_per_window;
  if (f.count >= p_.max_failures && now >= h.locked_until) {
    h.locked_until = now + p_.lockout;
    h.failures.clear();
    f.locked = true;
  }
  if (hosts_.size() > p_.max_hosts) prune(now);
  return f;
}

}  // namespace nanomrac::gateway
