#include "config/service_config.hpp"

#include <cmath>
#include <set>
#include <vector>
#include <stdexcept>

#include <yaml-cpp/yaml.h>

#include "config/yaml_keys.hpp"

namespace nanomrac::config {

namespace {
using Keys = std::set<std::string>;

void check_keys(const YAML::Node& n, const std::string& where, const Keys& allowed) {
  if (const std::string m = unknown_key_message(n, where, allowed); !m.empty()) throw std::invalid_argument(m);
}

template <typename T>
void get(const YAML::Node& n, const std::string& where, const char* key, T& out) {
  if (!n[key]) return;
  try {
    out = n[key].as<T>();
  } catch (const YAML::Exception&) {
    throw std::invalid_argument(where + "." + key + " = '" + YAML::Dump(n[key]) + "' has the wrong type");
  }
}
}  // namespace

ServiceConfig::ServiceConfig() { sim.theta_delay = 400; }

const char* to_string(LoopSettings::Clock c) noexcept {
  switch (c) {
    case LoopSettings::Clock::kRealtime: return "realtime";
    case LoopSettings::Clock::kLockstep: return "lockstep";
    case LoopSettings::Clock::kFreerun: return "freerun";
  }
  return "?";
}

ServiceConfig load_service_config(const std::string& path) {
  ServiceConfig c;
  if (path.empty()) return c;
  YAML::Node root;
  try {
    root = YAML::LoadFile(path);
  } catch (const YAML::BadFile&) {
    throw std::invalid_argument("config " + path + ": cannot read the file");
  } catch (const YAML::Exception& e) {
    throw std::invalid_argument("config " + path + ": invalid YAML: " + e.what());
  }
  if (root.IsNull()) return c;
  check_keys(root, path, {"dds", "experiment", "design", "estimator", "twin", "loop"});
  if (auto n = root["dds"]) {
    check_keys(n, "dds", {"domain", "transport"});
    get(n, "dds", "domain", c.domain);
    get(n, "dds", "transport", c.transport);
    if (c.transport != "udp" && c.transport != "shm")
      throw std::invalid_argument("dds.transport = '" + c.transport + "' is unknown (allowed: udp, shm)");
  }
  auto& s = c.sim;
  if (auto n = root["experiment"]) {
    check_keys(n, "experiment", {"name", "duration", "amplitude", "fr", "change_time"});
    std::string name;
    get(n, "experiment", "name", name);
    if (!name.empty()) s.experiment = sim::preset(name);
    get(n, "experiment", "duration", s.experiment.duration_s);
    get(n, "experiment", "amplitude", s.experiment.amplitude_um);
    get(n, "experiment", "fr", s.experiment.fr_hz);
    get(n, "experiment", "change_time", s.experiment.change_time_s);
  }
  // The pre-filter's W2 sits on the reference's fundamental.
  s.estimator.prefilter.fr_hz = s.experiment.fr_hz;
  if (auto n = root["design"]) {
    check_keys(n, "design", {"fc", "fm", "fl", "fs"});
    double fc = 1100, fm = 900, fl = 900, fs = 40000;
    get(n, "design", "fc", fc);
    get(n, "design", "fm", fm);
    get(n, "design", "fl", fl);
    get(n, "design", "fs", fs);
    s.estimator.spec = control::DesignSpec::from_hz(fc, fm, fl, fs);
  }
  if (auto n = root["estimator"]) {
    check_keys(n, "estimator", {"law", "prefilter", "map_every", "theta_delay", "kappa", "alpha0", "gamma",
                                "projection", "dead_zone", "initial_estimate_scale"});
    std::string law, pf;
    get(n, "estimator", "law", law);
    get(n, "estimator", "prefilter", pf);
    if (!law.empty()) s.estimator.law.kind = estimation::parse_law_kind(law);
    if (!pf.empty()) s.estimator.prefilter.kind = estimation::parse_prefilter_kind(pf);
    get(n, "estimator", "map_every", s.estimator.map_every);
    get(n, "estimator", "theta_delay", s.theta_delay);
    get(n, "estimator", "kappa", s.estimator.law.kappa);
    get(n, "estimator", "alpha0", s.estimator.law.alpha0);
    if (n["gamma"]) {
      std::vector<double> g;
      get(n, "estimator", "gamma", g);
      if (g.size() != 3) throw std::invalid_argument("estimator.gamma: expected 3 numbers [g_b0, g_a1, g_a0]");
      s.estimator.law.gamma = {g[0], g[1], g[2]};
    }
    get(n, "estimator", "projection", s.estimator.law.projection);
    get(n, "estimator", "dead_zone", s.estimator.law.dead_zone);
    get(n, "estimator", "initial_estimate_scale", s.initial_estimate_scale);
  }
  if (auto n = root["twin"]) {
    check_keys(n, "twin", {"mode", "seed"});
    std::string mode;
    get(n, "twin", "mode", mode);
    if (mode == "ideal") s.twin.mode = twin::TwinParams::Mode::kIdeal;
    else if (mode == "twin") s.twin.mode = twin::TwinParams::Mode::kTwin;
    else if (!mode.empty()) throw std::invalid_argument("twin.mode = '" + mode + "' is unknown (allowed: ideal, twin)");
    get(n, "twin", "seed", s.twin.seed);
  }
  if (auto n = root["loop"]) {
    check_keys(n, "loop", {"clock", "daq", "daq_timeout_ms", "estimator_timeout_ms", "status_period_ms", "safe_u",
                           "anti_windup", "rt"});
    std::string clock, daq;
    get(n, "loop", "clock", clock);
    if (clock == "realtime") c.loop.clock = LoopSettings::Clock::kRealtime;
    else if (clock == "lockstep") c.loop.clock = LoopSettings::Clock::kLockstep;
    else if (clock == "freerun") c.loop.clock = LoopSettings::Clock::kFreerun;
    else if (!clock.empty())
      throw std::invalid_argument("loop.clock = '" + clock + "' is unknown (allowed: realtime, lockstep, freerun)");
    get(n, "loop", "daq", daq);
    if (daq == "twin") c.loop.daq = LoopSettings::Daq::kTwin;
    else if (daq == "dds") c.loop.daq = LoopSettings::Daq::kDds;
    else if (!daq.empty()) throw std::invalid_argument("loop.daq = '" + daq + "' is unknown (allowed: twin, dds)");
    get(n, "loop", "daq_timeout_ms", c.loop.daq_timeout_ms);
    get(n, "loop", "estimator_timeout_ms", c.loop.estimator_timeout_ms);
    get(n, "loop", "status_period_ms", c.loop.status_period_ms);
    get(n, "loop", "safe_u", c.loop.safe_u);
    get(n, "loop", "anti_windup", s.anti_windup);
    if (auto r = n["rt"]) {
      check_keys(r, "loop.rt", {"lock_memory", "cpu", "priority", "spin_us"});
      get(r, "loop.rt", "lock_memory", c.loop.rt.lock_memory);
      get(r, "loop.rt", "cpu", c.loop.rt.cpu);
      get(r, "loop.rt", "priority", c.loop.rt.priority);
      get(r, "loop.rt", "spin_us", c.loop.rt.spin_us);
    }
  }
  return c;
}

void validate(const ServiceConfig& c) {
  sim::validate(c.sim);
  twin::TwinParams t = c.sim.twin;
  twin::validate(t);
  auto range = [](const char* name, int v, int lo, int hi) {
    if (v < lo || v > hi)
      throw std::invalid_argument(std::string(name) + " = " + std::to_string(v) + " is out of range [" +
                                  std::to_string(lo) + ", " + std::to_string(hi) + "]");
  };
  range("loop.daq_timeout_ms", c.loop.daq_timeout_ms, 1, 600000);
  range("loop.estimator_timeout_ms", c.loop.estimator_timeout_ms, 1, 600000);
  range("loop.status_period_ms", c.loop.status_period_ms, 10, 60000);
  range("loop.rt.priority", c.loop.rt.priority, 0, 99);
  if (c.domain != -1) range("dds.domain", c.domain, 0, 232);
  if (!std::isfinite(c.loop.safe_u)) throw std::invalid_argument("loop.safe_u must be finite");
  if (!(c.loop.rt.spin_us >= 0.0) || c.loop.rt.spin_us >= 1e6 / c.sim.estimator.spec.fs)
    throw std::invalid_argument("loop.rt.spin_us = " + std::to_string(c.loop.rt.spin_us) +
                                " must be in [0, one period)");
  if (c.loop.clock == LoopSettings::Clock::kLockstep && c.sim.theta_delay < 2 * 200)
    throw std::invalid_argument("estimator.theta_delay = " + std::to_string(c.sim.theta_delay) +
                                " samples is too short for lockstep: at least two sample blocks (400) so that the "
                                "block with the mapped sample reaches the estimator before valid_from");
}

}  // namespace nanomrac::config
