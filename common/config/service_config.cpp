#include "config/service_config.hpp"

#include <cmath>
#include <limits>
#include <filesystem>
#include <set>
#include <sstream>
#include <stdexcept>
#include <vector>

#include <yaml-cpp/yaml.h>

#include "config/yaml_file.hpp"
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
    std::string v = YAML::Dump(n[key]);
    if (v.size() > 40) v = v.substr(0, 40) + "...";
    throw std::invalid_argument(where + "." + key + " = '" + v + "' has the wrong type");
  }
}

std::vector<double> triple(const YAML::Node& n, const std::string& where, const char* key, const char* what) {
  std::vector<double> v;
  get(n, where, key, v);
  if (v.size() != 3) throw std::invalid_argument(where + "." + key + ": expected 3 numbers " + what);
  return v;
}

void range(const char* name, int v, int lo, int hi) {
  if (v < lo || v > hi)
    throw std::invalid_argument(std::string(name) + " = " + std::to_string(v) + " is out of range [" +
                                std::to_string(lo) + ", " + std::to_string(hi) + "]");
}

void load(const YAML::Node& root, const std::string& where, ServiceConfig& c) {
  if (root.IsNull()) return;
  check_keys(root, where, {"dds", "experiment", "design", "estimator", "twin", "loop"});
  if (auto n = root["dds"]) {
    check_keys(n, "dds", {"domain", "transport", "discovery_servers", "security"});
    get(n, "dds", "domain", c.dds.domain);
    get(n, "dds", "transport", c.dds.transport);
    get(n, "dds", "discovery_servers", c.dds.discovery_servers);
    if (auto sec = n["security"]) {
      if (!sec.IsMap()) throw std::invalid_argument("dds.security: expected {dir: DIR, identity: NAME}");
      check_keys(sec, "dds.security", {"dir", "identity"});
      get(sec, "dds.security", "dir", c.dds.security_dir);
      get(sec, "dds.security", "identity", c.dds.security_identity);
      if (c.dds.security_dir.empty() != c.dds.security_identity.empty())
        throw std::invalid_argument("dds.security: give both dir and identity (dir '" + c.dds.security_dir +
                                    "', identity '" + c.dds.security_identity + "')");
    }
    if (c.dds.transport != "udp" && c.dds.transport != "shm")
      throw std::invalid_argument("dds.transport = '" + c.dds.transport + "' is unknown (allowed: udp, shm)");
    if (!c.dds.security_dir.empty() && !c.dds.discovery_servers.empty())
      throw std::invalid_argument("dds.security with dds.discovery_servers '" + c.dds.discovery_servers +
                                  "': Fast DDS 2.9 cannot authenticate through a discovery server (docs/security.md)");
  }
  if (auto n = root["experiment"]) {
    check_keys(n, "experiment", {"name", "reference", "duration", "amplitude", "fr", "change_time", "payload_at_start",
                                 "adapt", "initial_estimate_scale", "initial_estimate"});
    std::string name, ref;
    get(n, "experiment", "name", name);
    if (!name.empty()) c.run = loop::preset(name);
    get(n, "experiment", "reference", ref);
    if (!ref.empty()) c.run.reference = loop::parse_reference_kind(ref);
    get(n, "experiment", "duration", c.run.duration_s);
    get(n, "experiment", "amplitude", c.run.amplitude_um);
    get(n, "experiment", "fr", c.run.fr_hz);
    get(n, "experiment", "change_time", c.run.change_time_s);
    get(n, "experiment", "payload_at_start", c.run.payload_at_start);
    get(n, "experiment", "adapt", c.run.adapt);
    get(n, "experiment", "initial_estimate_scale", c.run.initial_estimate_scale);
    if (n["initial_estimate"]) {
      const auto v = triple(n, "experiment", "initial_estimate", "[b0, a1, a0]");
      c.run.initial_estimate = control::PlantParameters{v[0], v[1], v[2]};
    }
    if (n["change_time"]) loop::validate_change_time(c.run);
  }
  auto& e = c.estimator;
  if (auto n = root["design"]) {
    check_keys(n, "design", {"fc", "fm", "fl", "fs"});
    // Unset keys keep the values in force (the paper's by default).
    double fc = e.spec.omega_c / (2 * M_PI), fm = e.spec.omega_m / (2 * M_PI), fl = e.spec.omega_l / (2 * M_PI);
    double fs = e.spec.fs;
    get(n, "design", "fc", fc);
    get(n, "design", "fm", fm);
    get(n, "design", "fl", fl);
    get(n, "design", "fs", fs);
    e.spec = control::DesignSpec::from_hz(fc, fm, fl, fs);
  }
  if (auto n = root["estimator"]) {
    check_keys(n, "estimator", {"law", "prefilter", "map_every", "theta_delay", "kappa", "alpha0", "gamma",
                                "projection", "dead_zone"});
    std::string law, pf;
    get(n, "estimator", "law", law);
    get(n, "estimator", "prefilter", pf);
    try {
      if (!law.empty()) e.law.kind = estimation::parse_law_kind(law);
    } catch (const std::invalid_argument& err) {
      throw std::invalid_argument(std::string("estimator.law: ") + err.what());
    }
    try {
      if (!pf.empty()) e.prefilter.kind = estimation::parse_prefilter_kind(pf);
    } catch (const std::invalid_argument& err) {
      throw std::invalid_argument(std::string("estimator.prefilter: ") + err.what());
    }
    get(n, "estimator", "map_every", e.map_every);
    get(n, "estimator", "theta_delay", c.theta_delay);
    get(n, "estimator", "kappa", e.law.kappa);
    get(n, "estimator", "alpha0", e.law.alpha0);
    if (n["gamma"]) {
      const auto g = triple(n, "estimator", "gamma", "[g_b0, g_a1, g_a0]");
      e.law.gamma = {g[0], g[1], g[2]};
    }
    get(n, "estimator", "projection", e.law.projection);
    get(n, "estimator", "dead_zone", e.law.dead_zone);
  }
  if (auto n = root["twin"]) {
    check_keys(n, "twin", {"mode", "seed"});
    std::string mode;
    get(n, "twin", "mode", mode);
    if (mode == "ideal") c.twin.mode = twin::TwinParams::Mode::kIdeal;
    else if (mode == "twin") c.twin.mode = twin::TwinParams::Mode::kTwin;
    else if (!mode.empty()) throw std::invalid_argument("twin.mode = '" + mode + "' is unknown (allowed: ideal, twin)");
    get(n, "twin", "seed", c.twin.seed);
  }
  if (auto n = root["loop"]) {
    check_keys(n, "loop", {"clock", "daq", "daq_timeout_ms", "estimator_timeout_ms", "status_period_ms", "safe_u",
                           "anti_windup", "harmonics", "harmonic_rate", "harmonic_first", "guard", "rt"});
    std::string clock, daq;
    get(n, "loop", "clock", clock);
    if (!clock.empty()) c.loop.clock = parse_clock(clock);
    get(n, "loop", "daq", daq);
    if (daq == "twin") c.loop.daq = LoopSettings::Daq::kTwin;
    else if (daq == "dds") c.loop.daq = LoopSettings::Daq::kDds;
    else if (!daq.empty()) throw std::invalid_argument("loop.daq = '" + daq + "' is unknown (allowed: twin, dds)");
    get(n, "loop", "daq_timeout_ms", c.loop.daq_timeout_ms);
    get(n, "loop", "estimator_timeout_ms", c.loop.estimator_timeout_ms);
    get(n, "loop", "status_period_ms", c.loop.status_period_ms);
    get(n, "loop", "safe_u", c.loop.safe_u);
    get(n, "loop", "anti_windup", c.loop.anti_windup);
    get(n, "loop", "harmonics", c.loop.harmonics);
    get(n, "loop", "harmonic_rate", c.loop.harmonic_rate);
    get(n, "loop", "harmonic_first", c.loop.harmonic_first);
    if (auto g = n["guard"]) {
      check_keys(g, "loop.guard", {"max_error_um", "max_error_ms", "max_position_um", "max_saturation_ms"});
      get(g, "loop.guard", "max_error_um", c.loop.guard.max_error_um);
      get(g, "loop.guard", "max_error_ms", c.loop.guard.max_error_ms);
      get(g, "loop.guard", "max_position_um", c.loop.guard.max_position_um);
      get(g, "loop.guard", "max_saturation_ms", c.loop.guard.max_saturation_ms);
    }
    if (auto r = n["rt"]) {
      check_keys(r, "loop.rt", {"lock_memory", "cpu", "priority", "spin_us"});
      get(r, "loop.rt", "lock_memory", c.loop.rt.lock_memory);
      get(r, "loop.rt", "cpu", c.loop.rt.cpu);
      get(r, "loop.rt", "priority", c.loop.rt.priority);
      get(r, "loop.rt", "spin_us", c.loop.rt.spin_us);
    }
  }
}
}  // namespace

const char* to_string(LoopSettings::Clock c) noexcept {
  switch (c) {
    case LoopSettings::Clock::kRealtime: return "realtime";
    case LoopSettings::Clock::kLockstep: return "lockstep";
    case LoopSettings::Clock::kFreerun: return "freerun";
  }
  return "?";
}

LoopSettings::Clock parse_clock(const std::string& s) {
  if (s == "realtime") return LoopSettings::Clock::kRealtime;
  if (s == "lockstep") return LoopSettings::Clock::kLockstep;
  if (s == "freerun") return LoopSettings::Clock::kFreerun;
  throw std::invalid_argument("loop.clock = '" + s + "' is unknown (allowed: realtime, lockstep, freerun)");
}

ServiceConfig load_service_config(const std::string& path) {
  ServiceConfig c;
  if (path.empty()) return c;
  load(load_yaml_file(path), path, c);
  return c;
}

ServiceConfig parse_service_config(const std::string& yaml, const std::string& where) {
  ServiceConfig c;
  load(parse_yaml(yaml, where), where, c);
  return c;
}

std::vector<std::string> unsafe_settings(const ServiceConfig& c) {
  std::vector<std::string> out;
  const auto num = [](double v) {
    std::ostringstream o;
    o << v;
    return o.str();
  };
  const auto off = [&](const char* key, double v, const char* what) {
    if (v == 0.0) out.push_back(std::string(key) + " = 0: the " + what + " guard is off");
  };
  off("loop.guard.max_error_um", c.loop.guard.max_error_um, "tracking-error");
  off("loop.guard.max_error_ms", c.loop.guard.max_error_ms, "tracking-error");
  off("loop.guard.max_position_um", c.loop.guard.max_position_um, "position");
  off("loop.guard.max_saturation_ms", c.loop.guard.max_saturation_ms, "saturation");
  const auto slow = [&](const char* key, double ms, const char* who) {
    if (ms > kSafeTimeoutMs)
      out.push_back(std::string(key) + " = " + num(ms) + " ms: a lost " + who + " is noticed only after " +
                    num(ms / 1000.0) + " s (safe: <= " + num(kSafeTimeoutMs) + " ms)");
  };
  slow("loop.daq_timeout_ms", c.loop.daq_timeout_ms, "plant or DAQ");
  slow("loop.estimator_timeout_ms", c.loop.estimator_timeout_ms, "estimator");
  if (std::abs(c.loop.safe_u) > kSafeUMaxV)
    out.push_back("loop.safe_u = " + num(c.loop.safe_u) + " V: the stage is driven there on every stop and fault " +
                  "(safe: |safe_u| <= " + num(kSafeUMaxV) + " V)");
  return out;
}

void validate(const ServiceConfig& c) {
  try {
    estimation::validate(c.estimator);
  } catch (const std::invalid_argument& e) {
    // The design spec's messages name fc, fm, fl, fs: say which section they are in.
    const std::string m = e.what();
    if (m.size() > 3 && m[0] == 'f' && std::string("cmls").find(m[1]) != std::string::npos && m[2] == ' ')
      throw std::invalid_argument("design." + m);
    throw;
  }
  twin::TwinParams t = c.twin;
  twin::validate(t);
  range("estimator.theta_delay", c.theta_delay, 1, 400000);
  range("loop.daq_timeout_ms", c.loop.daq_timeout_ms, 1, 600000);
  range("loop.estimator_timeout_ms", c.loop.estimator_timeout_ms, 1, 600000);
  range("loop.status_period_ms", c.loop.status_period_ms, 10, 60000);
  range("loop.rt.priority", c.loop.rt.priority, 0, 99);
  range("loop.rt.cpu", c.loop.rt.cpu, -1, 1023);
  range("loop.harmonics", c.loop.harmonics, 0, 16);
  range("loop.harmonic_first", c.loop.harmonic_first, 1, 31);
  if (!(c.loop.harmonic_rate > 0.0) || !(c.loop.harmonic_rate <= 1e4))
    throw std::invalid_argument("loop.harmonic_rate = " + control::format_number(c.loop.harmonic_rate) +
                                " 1/s is out of range (0, 10000]");
  if (c.dds.domain != -1) range("dds.domain", c.dds.domain, 0, 232);
  loop::validate(c.loop.guard);
  if (!std::isfinite(c.loop.safe_u) || std::abs(c.loop.safe_u) > c.twin.dac_range_v)
    throw std::invalid_argument("loop.safe_u = " + control::format_number(c.loop.safe_u) + " V is out of the DAC range [-" +
                                control::format_number(c.twin.dac_range_v) + ", " +
                                control::format_number(c.twin.dac_range_v) + "]");
  if (!(c.loop.rt.spin_us >= 0.0) || c.loop.rt.spin_us >= 1e6 / c.estimator.spec.fs)
    throw std::invalid_argument("loop.rt.spin_us = " + control::format_number(c.loop.rt.spin_us) +
                                " must be in [0, one period)");
  if (c.loop.clock == LoopSettings::Clock::kLockstep && c.theta_delay < 2 * 200)
    throw std::invalid_argument("estimator.theta_delay = " + std::to_string(c.theta_delay) +
                                " samples is too short for lockstep: at least two sample blocks (400) so that the "
                                "block with the mapped sample reaches the estimator before valid_from");
  sim::SimConfig s = to_sim(c, loop::preset("stationary-1"));
  s.experiment.duration_s = 1.0;
  sim::validate(s);
}

void validate_run(const ServiceConfig& c, const loop::RunSpec& run) {
  loop::validate(run, true);
  if (run.clock == LoopSettings::Clock::kLockstep && c.theta_delay < 2 * 200)
    throw std::invalid_argument("clock = lockstep needs estimator.theta_delay >= 400 (configured: " +
                                std::to_string(c.theta_delay) + ")");
}

sim::SimConfig to_sim(const ServiceConfig& c, const loop::RunSpec& run) {
  sim::SimConfig s;
  s.experiment = run;
  s.twin = c.twin;
  s.estimator = c.estimator;
  s.anti_windup = c.loop.anti_windup;
  s.theta_delay = c.theta_delay;
  s.harmonics = c.loop.harmonics;
  s.harmonic_rate = c.loop.harmonic_rate;
  s.harmonic_first = c.loop.harmonic_first;
  s.guard = c.loop.guard;
  return s;
}


namespace {
std::string num(double v) {
  if (std::isinf(v)) return v > 0 ? ".inf" : "-.inf";
  if (std::isnan(v)) return ".nan";
  char buf[40];
  std::snprintf(buf, sizeof buf, "%.17g", v);
  return buf;
}
const char* yes(bool b) { return b ? "true" : "false"; }
}  // namespace

std::string to_yaml(const ServiceConfig& c, const loop::RunSpec& run) {
  const auto& e = c.estimator;
  const auto& l = c.loop;
  std::string y = "# nanomrac configuration (every key; see deploy/configs/ for their meaning)\n";
  y += "dds:\n  domain: " + std::to_string(c.dds.domain) + "\n  transport: " + c.dds.transport +
       "\n  discovery_servers: \"" + c.dds.discovery_servers + "\"\n";
  if (!c.dds.security_dir.empty())
    y += "  security: {dir: \"" + c.dds.security_dir + "\", identity: \"" + c.dds.security_identity + "\"}\n";
  // A change time at or after the end of a limited run never happens (sim::twin_params):
  // written as never, since parse_service_config refuses it as asked for (validate_change_time).
  const bool change_in_run = run.unlimited() || !(run.change_time_s >= run.duration_s);
  y += "experiment:  # run '" + run.name + "'\n";
  y += std::string("  reference: ") + loop::to_string(run.reference) + "\n";
  y += "  duration: " + num(run.duration_s) + "\n  amplitude: " + num(run.amplitude_um) + "\n  fr: " + num(run.fr_hz) +
       "\n  change_time: " + num(change_in_run ? run.change_time_s : std::numeric_limits<double>::infinity()) +
       "\n  payload_at_start: " + yes(run.payload_at_start) +
       "\n  adapt: " + yes(run.adapt) + "\n  initial_estimate_scale: " + num(run.initial_estimate_scale) + "\n";
  if (run.initial_estimate)
    y += "  initial_estimate: [" + num(run.initial_estimate->b0) + ", " + num(run.initial_estimate->a1) + ", " +
         num(run.initial_estimate->a0) + "]\n";
  y += "design:\n  fc: " + num(e.spec.omega_c / (2 * M_PI)) + "\n  fm: " + num(e.spec.omega_m / (2 * M_PI)) +
       "\n  fl: " + num(e.spec.omega_l / (2 * M_PI)) + "\n  fs: " + num(e.spec.fs) + "\n";
  y += std::string("estimator:\n  law: ") + estimation::to_string(e.law.kind) +
       "\n  prefilter: " + estimation::to_string(e.prefilter.kind) + "\n  map_every: " + std::to_string(e.map_every) +
       "\n  theta_delay: " + std::to_string(c.theta_delay) + "\n  kappa: " + num(e.law.kappa) +
       "\n  alpha0: " + num(e.law.alpha0) + "\n  gamma: [" + num(e.law.gamma[0]) + ", " + num(e.law.gamma[1]) + ", " +
       num(e.law.gamma[2]) + "]\n  projection: " + yes(e.law.projection) + "\n  dead_zone: " + num(e.law.dead_zone) + "\n";
  y += std::string("twin:\n  mode: ") + (c.twin.mode == twin::TwinParams::Mode::kIdeal ? "ideal" : "twin") +
       "\n  seed: " + std::to_string(c.twin.seed) + "\n";
  y += std::string("loop:\n  clock: ") + to_string(l.clock) + "\n  daq: " + (l.daq == LoopSettings::Daq::kTwin ? "twin" : "dds") +
       "\n  daq_timeout_ms: " + std::to_string(l.daq_timeout_ms) +
       "\n  estimator_timeout_ms: " + std::to_string(l.estimator_timeout_ms) +
       "\n  status_period_ms: " + std::to_string(l.status_period_ms) + "\n  safe_u: " + num(l.safe_u) +
       "\n  anti_windup: " + yes(l.anti_windup) + "\n  harmonics: " + std::to_string(l.harmonics) +
       "\n  harmonic_rate: " + num(l.harmonic_rate) + "\n  harmonic_first: " + std::to_string(l.harmonic_first) +
       "\n  guard:\n    max_error_um: " + num(l.guard.max_error_um) + "\n    max_error_ms: " + num(l.guard.max_error_ms) +
       "\n    max_position_um: " + num(l.guard.max_position_um) +
       "\n    max_saturation_ms: " + num(l.guard.max_saturation_ms) + "\n  rt:\n    lock_memory: " + yes(l.rt.lock_memory) +
       "\n    cpu: " + std::to_string(l.rt.cpu) + "\n    priority: " + std::to_string(l.rt.priority) +
       "\n    spin_us: " + num(l.rt.spin_us) + "\n";
  return y;
}

}  // namespace nanomrac::config
