#pragma once
// What every nanomrac service does the same way: --help, --config FILE, --domain N,
// SIGINT/SIGTERM to a flag (with a stop deadline: stop_signal.hpp), configuration errors
// with the key and exit code 2; and daemon_main(), the one main of the daemons (estimator,
// plant, recorder, gateway; mrac-loop's main adds its one-shot mode and CPU placement to the
// same pieces). The services' work lives in managed nodes that know nothing of this
// (managed_node.hpp).

#include <atomic>
#include <chrono>
#include <csignal>
#include <cstdlib>
#include <functional>
#include <memory>
#include <string>
#include <utility>
#include <vector>

#include <CLI/CLI.hpp>
#include <spdlog/sinks/stdout_color_sinks.h>
#include <spdlog/spdlog.h>

#include "config/cli_args.hpp"
#include "config/service_config.hpp"
#include "dds/convert.hpp"
#include "dds/dds.hpp"
#include "dds/security.hpp"
#include "health/health_file.hpp"
#include "supervise.hpp"    // supervise: the crash supervisor
#include "stop_signal.hpp"  // g_stop, install_signal_handlers: SIGINT/SIGTERM with a deadline

namespace nanomrac::services {

/// Logs go to stderr, so that --json output on stdout stays machine-readable.
inline void init_logging() { spdlog::set_default_logger(spdlog::stderr_color_mt("nanomrac")); }

struct CommonArgs {
  std::string config;
  int domain = -1;
  std::string health_file;  // --health-file, else $NANOMRAC_HEALTH_FILE, else none
  bool no_supervise = false;
};

inline void add_common(CLI::App& app, CommonArgs& a) {
  init_logging();
  app.add_option("--config", a.config, "YAML configuration (see deploy/configs/; all keys optional)");
  app.add_option("--domain", a.domain, "DDS domain id (default: the config's dds.domain, $NANOMRAC_DOMAIN, 0)");
  app.add_flag("--no-supervise", a.no_supervise,
               "run without the crash supervisor that restarts the service when it dies of a signal (default: "
               "supervised unless $NANOMRAC_SUPERVISE is 0; services/common/supervise.hpp)");
}

/// --health-file, for the services with a lifecycle state (not the gateway: gRPC health).
inline void add_health(CLI::App& app, CommonArgs& a) {
  if (const char* h = std::getenv("NANOMRAC_HEALTH_FILE")) a.health_file = h;
  app.add_option("--health-file", a.health_file,
                 "rewrite this file with the lifecycle state every second, for healthchecks (`mrac health FILE`; "
                 "default $NANOMRAC_HEALTH_FILE, none)");
}

/// The health file of --health-file (common/health/health_file.hpp), fed from the main loop.
class Health {
 public:
  Health(const CommonArgs& a, const char* service) : w_(a.health_file, service) {}
  ~Health() { w_.remove(); }
  Health(const Health&) = delete;
  Health& operator=(const Health&) = delete;
  void update(msg::NodeState s, const std::string& reason) { w_.update(dds::to_string(s), reason); }

 private:
  health::Writer w_;
};

/// A follower's way out of a secured pair that never talks (Fast DDS 2.9 can leave two
/// participants discovered and never authenticated, for good: docs/security.md). When a peer
/// this service needs (by participant name, e.g. "mrac-loop") was discovered kRenewAfter ago
/// and is still not authenticated (nor refused: a refused peer is not counted), and the service
/// is supervised and not in a run, due() says so once: the service then ends with kExitRenew
/// and its supervisor starts it again, with a new participant and new handshakes, at most
/// kMaxRenewals times in 10 minutes. Only followers renew (estimator, plant, recorder), never
/// the loop: of a pair, one side only.
class Renewal {
 public:
  static constexpr std::chrono::seconds kRenewAfter{20};
  static constexpr int kMaxRenewals = 3;  // within 10 minutes (the supervisor counts them)
  Renewal(dds::Participant& p, const char* service, std::vector<std::string> needs)
      : p_(p), service_(service), needs_(std::move(needs)) {}
  [[nodiscard]] bool due(msg::NodeState state) {
    const auto now = std::chrono::steady_clock::now();
    if (now < next_) return false;
    next_ = now + std::chrono::seconds(1);
    if (!supervised() || state == msg::STATE_ACTIVE || gave_up_) return false;
    for (const auto& [name, id] : p_.unauthenticated(kRenewAfter))
      for (const auto& n : needs_)
        if (name == n) {
          const char* e = std::getenv("NANOMRAC_RENEWALS");
          if (e && std::atoi(e) >= kMaxRenewals) {
            spdlog::error("{}: {} ({}) has not authenticated with this participant, which was renewed {} times in "
                          "the last 10 min: not again (a participant that never authenticates may be a stranger's)",
                          service_, name, id, kMaxRenewals);
            gave_up_ = true;
            return false;
          }
          spdlog::warn("{}: {} ({}) was discovered {} s ago or more and has not authenticated with this participant "
                       "(Fast DDS 2.9's secured pair that never talks): ending with code {} for the supervisor to "
                       "start this service again with a new participant",
                       service_, name, id, kRenewAfter.count(), kExitRenew);
          return true;
        }
    return false;
  }

 private:
  dds::Participant& p_;
  const char* service_;
  std::vector<std::string> needs_;
  std::chrono::steady_clock::time_point next_{};
  bool gave_up_ = false;
};

/// A daemon's main loop (estimator, plant, recorder, gateway): spins the node until a stop,
/// feeding the health file, and shuts it down; kExitRenew when `renewal` says so (after the
/// node's shutdown), else 0.
template <typename Node>
int spin_until_stop(Node& node, Health& health, Renewal& renewal) {
  while (!g_stop.load()) {
    node.spin_once(std::chrono::milliseconds(50));
    health.update(node.state(), node.reason());
    if (renewal.due(node.state())) {
      node.shutdown();
      return kExitRenew;
    }
  }
  node.shutdown();
  return 0;
}

/// Parses the command line: -1 to go on, else the exit code (0 after --help, 2 for a bad
/// flag, with the reason printed).
inline int parse(CLI::App& app, int argc, char** argv) {
  if (const std::string m = config::empty_value_message(argc, argv); !m.empty()) {
    spdlog::error("{}: {}", app.get_name(), m);
    return 2;
  }
  try {
    app.parse(argc, argv);
    return -1;
  } catch (const CLI::CallForHelp& e) {
    return app.exit(e);
  } catch (const CLI::ParseError& e) {
    app.exit(e);
    return 2;
  }
}

/// Loads and validates; on error logs it and returns false (the caller exits with 2).
/// The domain: --domain, else the file's dds.domain, else $NANOMRAC_DOMAIN, else 0, each
/// checked against [0, 232].
inline bool load(const CommonArgs& a, config::ServiceConfig& out, const char* name) {
  try {
    out = config::load_service_config(a.config);
    if (a.domain != -1) {
      if (a.domain < 0 || a.domain > 232)
        throw std::invalid_argument("--domain " + std::to_string(a.domain) + " is out of range [0, 232]");
      out.dds.domain = a.domain;
    }
    config::validate(out);
    out.dds.domain = dds::domain_id(out.dds.domain);  // $NANOMRAC_DOMAIN checked here
    try {
      if (!out.dds.discovery_servers.empty()) dds::set_discovery_servers(out.dds.discovery_servers);
      (void)dds::discovery_servers();  // $NANOMRAC_DISCOVERY_SERVERS checked here
    } catch (const std::invalid_argument& e) {
      throw std::invalid_argument(std::string("dds.discovery_servers: ") + e.what());
    }
    if (!out.dds.security_dir.empty())
      dds::set_security(dds::security_from_dir(out.dds.security_dir, out.dds.security_identity));
    // Every file checked now ($NANOMRAC_DDS_SECURITY too): a missing, expired, foreign or
    // tampered one is a configuration error that names it, before any participant.
    if (const auto sec = dds::security(); sec.enabled()) dds::check_security(sec);
    return true;
  } catch (const std::exception& e) {
    spdlog::error("{}: configuration error: {}", name, e.what());
    return false;
  }
}

/// A daemon: its name (also its participant's), --help's line, the participants a renewal
/// waits for (Renewal), its own flags and their check after the configuration is loaded
/// (throws std::invalid_argument naming the flag: exit 2).
struct Daemon {
  const char* name;
  const char* description;
  std::vector<std::string> needs;
  std::function<void(CLI::App&)> add_options = {};
  std::function<void(const config::ServiceConfig&)> check = {};
  bool health_file = true;  // --health-file (false: the gateway, whose health is gRPC's)
};

/// The one main of the daemons: flags (common, health, the daemon's), the crash
/// supervisor, the configuration, the daemon's check, signals, the participant, the node
/// (make(participant, configuration) -> unique_ptr), the health file, the renewal, and the
/// spin until a stop. Exit codes: 0, 1 (a runtime error, logged), 2 (a bad flag or
/// configuration, named), kExitRenew.
template <typename Make>
int daemon_main(int argc, char** argv, const Daemon& d, Make&& make) {
  CLI::App app{d.description};
  CommonArgs args;
  add_common(app, args);
  if (d.health_file) add_health(app, args);
  if (d.add_options) d.add_options(app);
  if (const int rc = parse(app, argc, argv); rc >= 0) return rc;
  supervise(d.name, supervision_wanted(args.no_supervise));
  config::ServiceConfig cfg;
  if (!load(args, cfg, d.name)) return 2;
  if (d.check) try {
      d.check(cfg);
    } catch (const std::exception& e) {
      spdlog::error("{}: {}", d.name, e.what());
      return 2;
    }
  install_signal_handlers();
  try {
    dds::Participant part(cfg.dds.domain, d.name, cfg.dds.participant_profile());
    auto node = make(part, cfg);
    spdlog::info("{}: domain {}, up", d.name, part.domain());
    Health health(args, d.name);
    Renewal renewal(part, d.name, d.needs);
    return spin_until_stop(*node, health, renewal);
  } catch (const std::exception& e) {
    spdlog::error("{}: {}", d.name, e.what());
    return 1;
  }
}

}  // namespace nanomrac::services
