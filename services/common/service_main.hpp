#pragma once
// What every nanomrac service does the same way: --help, --config FILE, --domain N,
// SIGINT/SIGTERM to a flag, configuration errors with the key and exit code 2. The
// services' work lives in classes that know nothing of this (loop_node, ...).

#include <atomic>
#include <csignal>
#include <string>

#include <CLI/CLI.hpp>
#include <spdlog/sinks/stdout_color_sinks.h>
#include <spdlog/spdlog.h>

#include "config/service_config.hpp"

namespace nanomrac::services {

/// Set by SIGINT/SIGTERM.
inline std::atomic<bool> g_stop{false};

/// Logs go to stderr, so that --json output on stdout stays machine-readable.
inline void init_logging() { spdlog::set_default_logger(spdlog::stderr_color_mt("nanomrac")); }

inline void install_signal_handlers() {
  struct sigaction sa{};
  sa.sa_handler = [](int) { g_stop.store(true); };
  sigemptyset(&sa.sa_mask);
  sigaction(SIGINT, &sa, nullptr);
  sigaction(SIGTERM, &sa, nullptr);
}

struct CommonArgs {
  std::string config;
  int domain = -1;
};

inline void add_common(CLI::App& app, CommonArgs& a) {
  init_logging();
  app.add_option("--config", a.config, "YAML configuration (see deploy/configs/; all keys optional)");
  app.add_option("--domain", a.domain, "DDS domain id (default: the config's dds.domain, $NANOMRAC_DOMAIN, 0)");
}

/// Loads and validates; on error logs it and returns false (the caller exits with 2).
inline bool load(const CommonArgs& a, config::ServiceConfig& out, const char* name) {
  try {
    out = config::load_service_config(a.config);
    if (a.domain >= 0) out.dds.domain = a.domain;
    config::validate(out);
    return true;
  } catch (const std::exception& e) {
    spdlog::error("{}: configuration error: {}", name, e.what());
    return false;
  }
}

}  // namespace nanomrac::services
