#include "dds/identity.hpp"

#include <openssl/evp.h>
#include <openssl/x509.h>

#include <cstdio>
#include <memory>
#include <mutex>
#include <set>
#include <stdexcept>
#include <utility>
#include <vector>

namespace nanomrac::dds {

namespace {

// SHA-256 of the DER subject "O=nanomrac, CN=<identity>" (UTF8String, as make_dds_pki.sh's
// `openssl req -subj` writes it), shifted right by one bit with the top bit set: the first
// 6 bytes of the GUID prefix Fast DDS gives a participant holding that certificate.
std::array<std::uint8_t, 6> subject_prefix(const std::string& identity) {
  std::unique_ptr<X509_NAME, decltype(&X509_NAME_free)> n(X509_NAME_new(), X509_NAME_free);
  const auto add = [&](const char* field, const std::string& v) {
    if (!X509_NAME_add_entry_by_txt(n.get(), field, V_ASN1_UTF8STRING,
                                    reinterpret_cast<const unsigned char*>(v.data()), static_cast<int>(v.size()), -1, 0))
      throw std::runtime_error("identity: cannot build the subject name of '" + identity + "'");
  };
  add("O", "nanomrac");
  add("CN", identity);
  unsigned char md[EVP_MAX_MD_SIZE];
  unsigned int len = 0;
  if (!X509_NAME_digest(n.get(), EVP_sha256(), md, &len) || len < 6)
    throw std::runtime_error("identity: cannot hash the subject name of '" + identity + "'");
  std::array<std::uint8_t, 6> p{};
  p[0] = static_cast<std::uint8_t>(0x80 | (md[0] >> 1));
  for (int i = 1; i < 6; ++i) p[i] = static_cast<std::uint8_t>((md[i - 1] << 7) | (md[i] >> 1));
  p[5] &= 0xFE;  // bit 47 is the candidate key's, not the hash's
  return p;
}

const std::vector<std::pair<std::string, std::array<std::uint8_t, 6>>>& known() {
  static const auto table = [] {
    std::vector<std::pair<std::string, std::array<std::uint8_t, 6>>> t;
    for (const char* id : kIdentities) t.emplace_back(id, subject_prefix(id));
    return t;
  }();
  return table;
}

std::string hex(const GuidPrefix& p) {
  static const char* digits = "0123456789abcdef";
  std::string s;
  for (auto b : p) {
    s += digits[b >> 4];
    s += digits[b & 15];
  }
  return s;
}

std::mutex g_refused_mu;
std::map<std::string, std::uint64_t> g_refused;
std::set<std::pair<std::string, std::string>> g_logged;
std::uint64_t g_refused_total = 0;

}  // namespace

std::array<std::uint8_t, 6> identity_prefix(const std::string& identity) { return subject_prefix(identity); }

std::string identity_of(const GuidPrefix& prefix) {
  if ((prefix[0] & 0x80) == 0) return {};  // not an adjusted (secured) key
  for (const auto& [name, p] : known()) {
    bool same = true;
    for (int i = 0; i < 5 && same; ++i) same = p[i] == prefix[i];
    if (same && p[5] == (prefix[5] & 0xFE)) return name;
  }
  return {};
}

Sender sender_of(const GuidPrefix& prefix) { return Sender{hex(prefix), identity_of(prefix)}; }

bool listed(std::string_view publishers, std::string_view identity) noexcept {
  if (identity.empty()) return false;
  std::size_t from = 0;
  while (from < publishers.size()) {
    std::size_t end = publishers.find(' ', from);
    if (end == std::string_view::npos) end = publishers.size();
    if (publishers.substr(from, end - from) == identity) return true;
    from = end + 1;
  }
  return false;
}

std::string service_of(std::string_view identity) { return "mrac-" + std::string(identity); }

bool claims_consistent(const msg::CommandReply& r, std::string_view identity) noexcept {
  return r.responder().to_string() == "mrac-" + std::string(identity);
}
bool claims_consistent(const msg::NodeStatus& s, std::string_view identity) noexcept {
  return s.node().to_string() == "mrac-" + std::string(identity);
}

std::string_view issuer_participant(std::string_view issuer) noexcept {
  const std::size_t at = issuer.rfind('@');
  if (at == std::string_view::npos || issuer.size() - at - 1 != 24) return {};
  const std::string_view p = issuer.substr(at + 1);
  for (char ch : p)
    if (!((ch >= '0' && ch <= '9') || (ch >= 'a' && ch <= 'f'))) return {};
  return p;
}

bool issuer_consistent(const msg::Command& c, const Sender& s) noexcept {
  const std::string issuer = c.issuer().to_string();
  const std::string_view p = issuer_participant(issuer);
  return p.empty() || p == s.participant;
}

void note_refused(const std::string& topic, const Sender& s, const char* why) {
  std::uint64_t n = 0;
  bool first = false;
  {
    std::lock_guard lock(g_refused_mu);
    n = ++g_refused[topic];
    ++g_refused_total;
    first = g_logged.emplace(topic, s.participant).second;
  }
  if (first || n % 1000 == 0)
    std::fprintf(stderr, "[nanomrac] warning: %s from participant %s (identity %s) refused: %s (%llu refused on this topic)\n",
                 topic.c_str(), s.participant.c_str(), s.identity.empty() ? "none" : s.identity.c_str(), why,
                 static_cast<unsigned long long>(n));
}

std::map<std::string, std::uint64_t> refused_counts() {
  std::lock_guard lock(g_refused_mu);
  return g_refused;
}

std::uint64_t refused_total() {
  std::lock_guard lock(g_refused_mu);
  return g_refused_total;
}

}  // namespace nanomrac::dds
