#include "dds/dds.hpp"

#include <cerrno>
#include <cstdio>
#include <cstdlib>
#include <mutex>
#include <optional>
#include <set>

#include <arpa/inet.h>

#include <fastdds/dds/domain/DomainParticipantFactory.hpp>
#include <fastdds/dds/domain/DomainParticipantListener.hpp>
#include <fastdds/dds/log/Log.hpp>
#include <fastdds/dds/log/StdoutErrConsumer.hpp>
#include <fastdds/rtps/attributes/ServerAttributes.h>
#include <fastrtps/utils/IPLocator.h>

#include "dds/security.hpp"

namespace nanomrac::dds {

namespace {
// The n bytes at p as lower-case hex: GUID prefixes and writer ids, as logs and ids show them.
std::string hex_of(const unsigned char* p, std::size_t n) {
  static const char* hex = "0123456789abcdef";
  std::string s;
  s.reserve(2 * n);
  for (std::size_t i = 0; i < n; ++i) {
    s += hex[p[i] >> 4];
    s += hex[p[i] & 15];
  }
  return s;
}
}  // namespace

int domain_id(int configured) {
  int d = configured;
  if (d < 0) {
    const char* env = std::getenv("NANOMRAC_DOMAIN");
    if (env && *env) {
      char* end = nullptr;
      errno = 0;
      const long v = std::strtol(env, &end, 10);
      if (*end != '\0' || errno != 0 || v < 0 || v > 232)
        throw std::invalid_argument(std::string("NANOMRAC_DOMAIN = '") + std::string(env).substr(0, 40) +
                                    "' is not an integer in [0, 232]");
      d = static_cast<int>(v);
    } else {
      d = 0;
    }
  }
  if (d < 0 || d > 232) throw std::invalid_argument("DDS domain id " + std::to_string(d) + " is out of range [0, 232]");
  return d;
}

std::string default_profiles_path() {
  if (const char* env = std::getenv("NANOMRAC_DDS_PROFILES"); env && *env) return env;
  return NANOMRAC_SOURCE_DIR "/deploy/dds/profiles.xml";
}

void load_profiles(const std::string& path) {
  static std::mutex m;
  static std::set<std::string> loaded;
  std::lock_guard<std::mutex> lock(m);
  if (loaded.count(path)) return;
  if (fdds::DomainParticipantFactory::get_instance()->load_XML_profiles_file(path) != ReturnCode_t::RETCODE_OK)
    throw std::runtime_error("DDS: cannot load the QoS profiles file '" + path + "' (set NANOMRAC_DDS_PROFILES)");
  loaded.insert(path);
}

std::vector<DiscoveryServer> parse_discovery_servers(const std::string& s) {
  std::vector<DiscoveryServer> out;
  std::size_t from = 0;
  while (from <= s.size()) {
    const std::size_t comma = s.find(',', from);
    const std::string e = s.substr(from, comma == std::string::npos ? std::string::npos : comma - from);
    from = comma == std::string::npos ? s.size() + 1 : comma + 1;
    if (e.empty()) continue;
    const std::string why = "discovery server '" + e + "': expected [ID@]IPv4:PORT, e.g. 198.18.0.2:11811";
    DiscoveryServer d;
    std::string rest = e;
    if (const auto at = rest.find('@'); at != std::string::npos) {
      char* end = nullptr;
      const long id = std::strtol(rest.c_str(), &end, 10);
      if (end != rest.c_str() + at || id < 0 || id > 255) throw std::invalid_argument(why + " (ID in [0, 255])");
      d.id = static_cast<int>(id);
      rest = rest.substr(at + 1);
    }
    const auto colon = rest.rfind(':');
    if (colon == std::string::npos) throw std::invalid_argument(why);
    d.ip = rest.substr(0, colon);
    in_addr a{};
    if (inet_pton(AF_INET, d.ip.c_str(), &a) != 1) throw std::invalid_argument(why + " (not an IPv4 address)");
    char* end = nullptr;
    const long port = std::strtol(rest.c_str() + colon + 1, &end, 10);
    if (*end != '\0' || colon + 1 == rest.size() || port < 1 || port > 65535)
      throw std::invalid_argument(why + " (PORT in [1, 65535])");
    d.port = static_cast<int>(port);
    out.push_back(d);
  }
  return out;
}

namespace {
std::mutex g_discovery_mu;
std::optional<std::vector<DiscoveryServer>> g_discovery;  // set_discovery_servers(), else the environment
}  // namespace

void set_discovery_servers(const std::string& s) {
  auto v = parse_discovery_servers(s);
  std::lock_guard lock(g_discovery_mu);
  if (v.empty()) g_discovery.reset();
  else g_discovery = std::move(v);
}

std::vector<DiscoveryServer> discovery_servers() {
  {
    std::lock_guard lock(g_discovery_mu);
    if (g_discovery) return *g_discovery;
  }
  const char* env = std::getenv("NANOMRAC_DISCOVERY_SERVERS");
  if (!env || !*env) return {};
  try {
    return parse_discovery_servers(env);
  } catch (const std::invalid_argument& e) {
    throw std::invalid_argument(std::string("NANOMRAC_DISCOVERY_SERVERS: ") + e.what());
  }
}

OpenScope open_scope() {
  const char* env = std::getenv("NANOMRAC_DDS_OPEN");
  const std::string v = env ? env : "";
  if (v.empty() || v == "loopback") return OpenScope::kLoopback;
  if (v == "network") return OpenScope::kNetwork;
  throw std::invalid_argument("NANOMRAC_DDS_OPEN = '" + v.substr(0, 40) + "' is unknown (allowed: loopback, network)");
}

namespace {
// Once per process: what an open domain leaves open, said where the service's log starts.
void warn_open(int domain, OpenScope scope) {
  static std::once_flag once;
  std::call_once(once, [&] {
    // On stderr, not spdlog's stdout: the CLI's stdout is JSON or CSV.
    std::fprintf(
        stderr,
        "[nanomrac] warning: DDS domain %d is OPEN (no DDS Security): every topic (samples, theta_c, commands, "
        "replies, status, audit) can be read, and every command sent, by any process %s; bound to %s. For a closed "
        "domain set NANOMRAC_DDS_SECURITY / dds.security (deploy/lab.sh and deploy/launch.sh do by default; "
        "docs/security.md)\n",
        domain, scope == OpenScope::kLoopback ? "on this host" : "that reaches this host's network",
        scope == OpenScope::kLoopback ? "loopback (127.0.0.1)" : "EVERY network interface (NANOMRAC_DDS_OPEN=network)");
  });
}
}  // namespace

// What Fast DDS decides about other participants and says nowhere (its Info log is compiled
// out of Debian's build): a peer dropped because its lease ended while it still runs (a
// starved process), refused by authentication, or discovered and never authenticated. Said
// on stderr, one line each. With DDS Security in Fast DDS 2.9 a pair of participants can stay
// unauthenticated for good (e.g. one that was dropped and rediscovered: its stale handshake
// reply is refused on every resend), which is "a secured pair that never talks" from outside
// (docs/security.md); unauthenticated() names such peers so that a service can renew its
// participant (services/common/service_main.hpp).
namespace {
// NANOMRAC_DDS_LOG=warning (set_library_log): every discovery and authentication event is said too.
std::atomic<bool> g_trace_peers{false};
bool trace_peers() { return g_trace_peers.load(std::memory_order_relaxed); }
}  // namespace

class ParticipantWatch final : public fdds::DomainParticipantListener {
 public:
  using Clock = std::chrono::steady_clock;
  ParticipantWatch(std::string name, bool secured) : name_(std::move(name)), secured_(secured) {}
  void on_participant_discovery(fdds::DomainParticipant*,
                                eprosima::fastrtps::rtps::ParticipantDiscoveryInfo&& info) override {
    using S = eprosima::fastrtps::rtps::ParticipantDiscoveryInfo;
    const std::string id = prefix_of(info.info.m_guid.guidPrefix);
    if (trace_peers())
      std::fprintf(stderr, "[nanomrac] dds: %s: discovery %d '%s' %s\n", name_.c_str(), static_cast<int>(info.status),
                   info.info.m_participantName.c_str(), id.c_str());
    std::lock_guard lk(mu_);
    if (info.status == S::DISCOVERED_PARTICIPANT) {
      Peer& p = peers_[id];
      p.name = info.info.m_participantName.to_string();
      if (p.discovered == Clock::time_point{}) p.discovered = Clock::now();
      return;
    }
    if (info.status != S::REMOVED_PARTICIPANT && info.status != S::DROPPED_PARTICIPANT) return;
    peers_.erase(id);
    if (info.status == S::DROPPED_PARTICIPANT && dropped_.say())
      std::fprintf(stderr,
                   "[nanomrac] dds: %s: participant '%s' (%s) dropped: no announcement from it within its lease%s\n",
                   name_.c_str(), info.info.m_participantName.c_str(), id.c_str(), dropped_.more().c_str());
  }
  void onParticipantAuthentication(fdds::DomainParticipant*,
                                   eprosima::fastrtps::rtps::ParticipantAuthenticationInfo&& info) override {
    using A = eprosima::fastrtps::rtps::ParticipantAuthenticationInfo;
    const std::string id = prefix_of(info.guid.guidPrefix);
    if (trace_peers())
      std::fprintf(stderr, "[nanomrac] dds: %s: authentication %d %s\n", name_.c_str(), static_cast<int>(info.status),
                   id.c_str());
    std::lock_guard lk(mu_);
    if (info.status == A::AUTHORIZED_PARTICIPANT) {
      peers_[id].authorized = true;
      return;
    }
    peers_[id].refused = true;  // not "never authenticated": refused (a stranger, a bad certificate)
    if (refused_.say())
      std::fprintf(stderr, "[nanomrac] dds: %s: participant %s failed authentication (refused)%s\n", name_.c_str(),
                   id.c_str(), refused_.more().c_str());
  }
  /// "NAME (GUID prefix)" of each peer discovered longer than `older_than` ago and not
  /// authenticated (secured participants only); each is said once on stderr.
  std::vector<std::pair<std::string, std::string>> unauthenticated(std::chrono::milliseconds older_than) {
    std::vector<std::pair<std::string, std::string>> out;
    if (!secured_) return out;
    const auto now = Clock::now();
    std::lock_guard lk(mu_);
    for (auto& [id, p] : peers_) {
      if (p.authorized || p.refused || p.discovered == Clock::time_point{} || now - p.discovered < older_than)
        continue;
      out.emplace_back(p.name, id);
      if (!p.said)
        std::fprintf(stderr, "[nanomrac] dds: %s: participant '%s' (%s) discovered %.0f s ago and not authenticated\n",
                     name_.c_str(), p.name.c_str(), id.c_str(),
                     std::chrono::duration<double>(now - p.discovered).count());
      p.said = true;
    }
    return out;
  }
  std::vector<Participant::Peer> peers() {
    std::vector<Participant::Peer> out;
    const auto now = Clock::now();
    std::lock_guard lk(mu_);
    for (const auto& [id, p] : peers_)
      if (p.discovered != Clock::time_point{})
        out.push_back({p.name, id, !secured_ || p.authorized, p.refused,
                       std::chrono::duration_cast<std::chrono::milliseconds>(now - p.discovered)});
    return out;
  }

 private:
  struct Peer {
    std::string name;
    Clock::time_point discovered{};
    bool authorized = false, refused = false, said = false;
  };
  static std::string prefix_of(const eprosima::fastrtps::rtps::GuidPrefix_t& g) {
    return hex_of(g.value, sizeof g.value);
  }
  // A storm of strangers (tests/support/discovery_churn.cpp) must not fill the log: the
  // first 5 of a kind are said, then one line per 10 s with how many were not.
  struct Limiter {
    std::uint64_t total = 0, said_at_total = 0;
    Clock::time_point said{};
    bool say() {
      ++total;
      const auto now = Clock::now();
      if (total > 5 && now - said < std::chrono::seconds(10)) return false;
      said = now;
      return true;
    }
    std::string more() {
      const std::uint64_t skipped = total - said_at_total - 1;
      said_at_total = total;
      return skipped == 0 ? std::string() : " (and " + std::to_string(skipped) + " more not said since the last)";
    }
  };
  std::string name_;
  bool secured_;
  std::mutex mu_;  // guards peers_ and the limiters
  std::map<std::string, Peer> peers_;  // by GUID prefix
  Limiter dropped_, refused_;
};

std::vector<std::pair<std::string, std::string>> Participant::unauthenticated(std::chrono::milliseconds older_than) {
  return watch_ ? watch_->unauthenticated(older_than) : std::vector<std::pair<std::string, std::string>>{};
}

std::vector<Participant::Peer> Participant::peers() { return watch_ ? watch_->peers() : std::vector<Peer>{}; }

namespace {
// NANOMRAC_DDS_LOG=warning: Fast DDS's own warnings too (its default is errors only; its
// Info level is compiled out of Debian's build) and each participant's discovery and
// authentication events (ParticipantWatch), for diagnosing discovery and security.
void set_library_log() {
  static std::once_flag once;
  std::call_once(once, [] {
    // Fast DDS's messages on stderr, as every log of ours (its default consumer writes the
    // less severe ones on stdout, into a client's --json output: `mrac ctl status` with
    // NANOMRAC_DDS_LOG=warning printed its warnings before the JSON).
    auto consumer = std::make_unique<eprosima::fastdds::dds::StdoutErrConsumer>();
    consumer->stderr_threshold(eprosima::fastdds::dds::Log::Kind::Info);
    eprosima::fastdds::dds::Log::ClearConsumers();
    eprosima::fastdds::dds::Log::RegisterConsumer(std::move(consumer));
    const char* env = std::getenv("NANOMRAC_DDS_LOG");
    const std::string v = env ? env : "";
    if (v.empty() || v == "error") return;
    if (v != "warning")
      throw std::invalid_argument("NANOMRAC_DDS_LOG = '" + v.substr(0, 40) + "' is unknown (allowed: error, warning)");
    eprosima::fastdds::dds::Log::SetVerbosity(eprosima::fastdds::dds::Log::Kind::Warning);
    g_trace_peers = true;
  });
}
}  // namespace

Participant::Participant(int domain, const std::string& name, const std::string& profile) : domain_(domain_id(domain)) {
  set_library_log();
  load_profiles();
  const SecurityFiles sec = security();
  secured_ = sec.enabled();
  const auto servers = discovery_servers();
  std::string chosen = profile;
  if (!sec.enabled()) {
    const OpenScope scope = open_scope();
    if (scope == OpenScope::kLoopback && !servers.empty())
      throw std::invalid_argument("dds: discovery servers (" + servers.front().ip + ":" +
                                  std::to_string(servers.front().port) +
                                  ") on an open domain: an open domain is bound to loopback unless "
                                  "NANOMRAC_DDS_OPEN=network says otherwise (docs/security.md)");
    if (scope == OpenScope::kLoopback) chosen = profile + "_loopback";
    warn_open(domain_, scope);
  }
  fdds::DomainParticipantQos qos = fdds::PARTICIPANT_QOS_DEFAULT;
  if (fdds::DomainParticipantFactory::get_instance()->get_participant_qos_from_profile(chosen, qos) !=
      ReturnCode_t::RETCODE_OK)
    throw std::runtime_error("DDS: the profiles file has no participant profile '" + chosen + "'");
  qos.name(name);
  if (!servers.empty()) {
    // Secured participants cannot discover each other through a server in Fast DDS 2.9:
    // the server never marks the secure discovery endpoints available (secure discovery
    // through a server came with Fast DDS 2.10), and they would silently find no one.
    if (sec.enabled())
      throw std::invalid_argument(
          "dds: DDS Security (" + sec.certificate + ") and discovery servers (" + servers.front().ip + ":" +
          std::to_string(servers.front().port) +
          ") together: Fast DDS 2.9 cannot authenticate through a discovery server; use multicast discovery "
          "(no dds.discovery_servers / NANOMRAC_DISCOVERY_SERVERS) with security, or no security (docs/security.md)");
    // A client of the discovery servers: participants find each other through them, over
    // unicast; data still flows peer to peer.
    namespace rtps = eprosima::fastrtps::rtps;
    auto& dc = qos.wire_protocol().builtin.discovery_config;
    dc.discoveryProtocol = rtps::DiscoveryProtocol_t::CLIENT;
    dc.m_DiscoveryServers.clear();
    for (const auto& s : servers) {
      rtps::RemoteServerAttributes r;
      if (!rtps::get_server_client_default_guidPrefix(s.id, r.guidPrefix))
        throw std::invalid_argument("discovery server id " + std::to_string(s.id) + " has no default GUID prefix");
      rtps::Locator_t loc;
      rtps::IPLocator::setIPv4(loc, s.ip);
      loc.port = static_cast<std::uint32_t>(s.port);
      r.metatrafficUnicastLocatorList.push_back(loc);
      dc.m_DiscoveryServers.push_back(r);
    }
  }
  if (sec.enabled()) {
    check_security(sec);  // a bad file is named here, not as Fast DDS's "cannot create"
    for (const auto& [k, v] : security_properties(sec)) qos.properties().properties().emplace_back(k, v);
  }
  watch_ = std::make_unique<ParticipantWatch>(name, secured_);
  // StatusMask::none(): the discovery and authentication callbacks only; no entity status
  // bubbles up to this listener.
  p_ = fdds::DomainParticipantFactory::get_instance()->create_participant(domain_, qos, watch_.get(),
                                                                          fdds::StatusMask::none());
  if (!p_)
    throw std::runtime_error("DDS: cannot create participant '" + name + "' on domain " + std::to_string(domain_) +
                             (sec.enabled() ? " with DDS Security (" + sec.certificate +
                                                  "): its permissions do not allow this domain, or the plugins refused "
                                                  "the files (Fast DDS's log above says which)"
                                            : std::string()));
}

Participant::~Participant() {
  if (!p_) return;
  p_->delete_contained_entities();
  fdds::DomainParticipantFactory::get_instance()->delete_participant(p_);
}

std::string writer_id(const fdds::SampleInfo& info) {
  const unsigned char* v = info.publication_handle.value;
  return hex_of(v, 12) + '.' + hex_of(v + 12, 4);
}

std::string participant_of(const std::string& writer_id) { return writer_id.substr(0, 24); }

void MatchedPeers::note(const fdds::InstanceHandle_t& h, int change) {
  const std::string id = hex_of(h.value, 12);  // the participant's part of the endpoint's GUID
  std::lock_guard lk(mu_);
  if ((count_[id] += change) <= 0) count_.erase(id);
}

std::vector<std::string> MatchedPeers::participants() const {
  std::lock_guard lk(mu_);
  std::vector<std::string> v;
  for (const auto& [id, n] : count_) v.push_back(id);
  return v;
}

bool MatchedPeers::common(const MatchedPeers& a, const MatchedPeers& b) {
  const auto pa = a.participants();
  for (const auto& id : b.participants())
    for (const auto& x : pa)
      if (x == id) return true;
  return false;
}

Sender sender_of(const fdds::SampleInfo& info) {
  GuidPrefix g{};
  for (std::size_t i = 0; i < g.size(); ++i) g[i] = static_cast<std::uint8_t>(info.publication_handle.value[i]);
  return sender_of(g);
}

const char* publishers_of(const std::string& topic) noexcept {
  for (const auto& t : topics::kAll)
    if (topic == t.name) return t.publishers;
  return "";
}

std::string Participant::id() const {
  const auto& v = p_->guid().guidPrefix.value;
  return hex_of(v, sizeof v);
}

fdds::Topic* Participant::topic(const std::string& name, fdds::TypeSupport type) {
  std::lock_guard lk(mu_);
  if (auto it = topics_.find(name); it != topics_.end()) return it->second;
  if (type.register_type(p_) != ReturnCode_t::RETCODE_OK)
    throw std::runtime_error("DDS: cannot register type '" + type.get_type_name() + "'");
  fdds::Topic* t = p_->create_topic(name, type.get_type_name(), fdds::TOPIC_QOS_DEFAULT);
  if (!t) throw std::runtime_error("DDS: cannot create topic '" + name + "'");
  topics_[name] = t;
  return t;
}

fdds::Publisher* Participant::publisher() {
  std::lock_guard lk(mu_);
  if (!pub_) pub_ = p_->create_publisher(fdds::PUBLISHER_QOS_DEFAULT);
  if (!pub_) throw std::runtime_error("DDS: cannot create a publisher");
  return pub_;
}

fdds::Subscriber* Participant::subscriber() {
  std::lock_guard lk(mu_);
  if (!sub_) sub_ = p_->create_subscriber(fdds::SUBSCRIBER_QOS_DEFAULT);
  if (!sub_) throw std::runtime_error("DDS: cannot create a subscriber");
  return sub_;
}

}  // namespace nanomrac::dds
