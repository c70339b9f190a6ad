#pragma once
// What every nanomrac service does the same way: --help, --config FILE, --domain N,
// SIGINT/SIGTERM to a flag, configuration errors with the key and exit code 2.

#include <atomic>
#include <csignal>
#include <string>

#include <CLI/CLI.hpp>
#include <spdlog/sinks/stdout_color_sinks.h>
#include <spdlog/spdlog.h>

#include <chrono>
#include <cmath>

#include "config/service_config.hpp"
#include "idl/nanomracPubSubTypes.h"
#include "sim/experiment.hpp"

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
    if (a.domain >= 0) out.domain = a.domain;
    config::validate(out);
    return true;
  } catch (const std::exception& e) {
    spdlog::error("{}: configuration error: {}", name, e.what());
    return false;
  }
}

/// The configuration as published by mrac-loop.
inline msg::Configuration to_msg(const config::ServiceConfig& c) {
  msg::Configuration m;
  const auto& e = c.sim.experiment;
  const auto& spec = c.sim.estimator.spec;
  const control::PlantParameters p0 = sim::initial_estimate(c.sim);
  m.run_id(static_cast<std::uint64_t>(std::chrono::system_clock::now().time_since_epoch().count()));
  m.fs_hz(spec.fs);
  m.fc_hz(spec.omega_c / (2 * M_PI));
  m.fm_hz(spec.omega_m / (2 * M_PI));
  m.fl_hz(spec.omega_l / (2 * M_PI));
  m.map_every(static_cast<std::uint32_t>(c.sim.estimator.map_every));
  m.theta_delay(static_cast<std::uint32_t>(c.sim.theta_delay));
  m.duration_s(e.duration_s);
  m.amplitude_um(e.amplitude_um);
  m.fr_hz(e.fr_hz);
  m.change_time_s(e.change_time_s);
  m.payload_at_start(e.payload_at_start);
  m.twin_ideal(c.sim.twin.mode == twin::TwinParams::Mode::kIdeal);
  m.twin_seed(c.sim.twin.seed);
  m.initial_b0(p0.b0);
  m.initial_a1(p0.a1);
  m.initial_a0(p0.a0);
  m.clock(static_cast<std::uint32_t>(c.loop.clock));
  return m;
}

/// What differs between two services' view of the run that matters to the estimator
/// (schedule, design, reference, initial estimate); empty when they agree.
inline std::string estimator_mismatch(const msg::Configuration& loop, const msg::Configuration& mine) {
  std::string out;
  auto cmp = [&](const char* name, double a, double b) {
    if (a != b) out += std::string(out.empty() ? "" : ", ") + name + ": loop " + std::to_string(a) + ", here " + std::to_string(b);
  };
  cmp("design.fs", loop.fs_hz(), mine.fs_hz());
  cmp("design.fc", loop.fc_hz(), mine.fc_hz());
  cmp("design.fm", loop.fm_hz(), mine.fm_hz());
  cmp("design.fl", loop.fl_hz(), mine.fl_hz());
  cmp("estimator.map_every", loop.map_every(), mine.map_every());
  cmp("estimator.theta_delay", loop.theta_delay(), mine.theta_delay());
  cmp("experiment.fr", loop.fr_hz(), mine.fr_hz());
  cmp("initial estimate b0", loop.initial_b0(), mine.initial_b0());
  cmp("initial estimate a1", loop.initial_a1(), mine.initial_a1());
  cmp("initial estimate a0", loop.initial_a0(), mine.initial_a0());
  return out;
}

}  // namespace nanomrac::services
