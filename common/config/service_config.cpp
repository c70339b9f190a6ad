#include "config/service_config.hpp"

#include <cmath>
#include <limits>
#include <filesystem>
#include <set>
#include <sstream>
#include <stdexcept>
#include <vector>

#include <yaml-cpp/yaml.h>

#include "config/fields.hpp"
#include "config/yaml_file.hpp"
#include "config/yaml_keys.hpp"
#include "loop/closed_loop.hpp"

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

/// The keys fields.def declares in a mapping ("loop": its fields and nested mappings;
/// "loop.guard": the nested mapping's fields).
Keys table_keys(const std::string& where) {
  Keys k;
#define NANOMRAC_FIELD(sec, key, member, unit, range, doc) \
  if (where == #sec) k.insert(#key);
#define NANOMRAC_FIELD_IN(sec, sub, key, member, unit, range, doc) \
  if (where == #sec) k.insert(#sub);                                  \
  if (where == #sec "." #sub) k.insert(#key);
#include "config/fields.def"
#undef NANOMRAC_FIELD
#undef NANOMRAC_FIELD_IN
  return k;
}

/// A mapping's keys: the table's and those the section maps by hand.
void check_section(const YAML::Node& n, const std::string& where, Keys by_hand) {
  const Keys t = table_keys(where);
  by_hand.insert(t.begin(), t.end());
  check_keys(n, where, by_hand);
}

/// The fields.def fields of one section, its nested mappings' included (each checked for
/// unknown keys).
void read_fields(const YAML::Node& n, const std::string& where, ServiceConfig& c) {
  Keys checked;  // each nested mapping's keys are checked once
#define NANOMRAC_FIELD(sec, key, member, unit, range, doc) \
  if (where == #sec) get(n, where, #key, c.member);
#define NANOMRAC_FIELD_IN(sec, sub, key, member, unit, range, doc)                                     \
  if (where == #sec && n[#sub]) {                                                                       \
    const YAML::Node m = n[#sub];                                                                       \
    if (checked.insert(#sub).second) check_keys(m, where + "." #sub, table_keys(where + "." #sub));     \
    get(m, where + "." #sub, #key, c.member);                                                           \
  }
#include "config/fields.def"
#undef NANOMRAC_FIELD
#undef NANOMRAC_FIELD_IN
}

/// dds: domain, transport, discovery servers, security.
void load_dds(const YAML::Node& n, ServiceConfig& c) {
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

/// experiment: the run a one-shot start uses (a preset, then its keys).
void load_experiment(const YAML::Node& n, ServiceConfig& c) {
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

/// design: the bandwidths of Section IV-A in Hz, and fs.
void load_design(const YAML::Node& n, ServiceConfig& c) {
  auto& e = c.estimator;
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

/// estimator: law, pre-filter, mapping schedule and gains.
void load_estimator(const YAML::Node& n, ServiceConfig& c) {
  auto& e = c.estimator;
  check_section(n, "estimator", {"law", "prefilter", "gamma"});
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
  read_fields(n, "estimator", c);
  if (n["gamma"]) {
    const auto g = triple(n, "estimator", "gamma", "[g_b0, g_a1, g_a0]");
    e.law.gamma = {g[0], g[1], g[2]};
  }
}

/// twin: the digital twin's mode and noise seed.
void load_twin(const YAML::Node& n, ServiceConfig& c) {
  check_section(n, "twin", {"mode"});
  std::string mode;
  get(n, "twin", "mode", mode);
  if (mode == "ideal") c.twin.mode = twin::TwinParams::Mode::kIdeal;
  else if (mode == "twin") c.twin.mode = twin::TwinParams::Mode::kTwin;
  else if (!mode.empty()) throw std::invalid_argument("twin.mode = '" + mode + "' is unknown (allowed: ideal, twin)");
  read_fields(n, "twin", c);
}

/// loop: clock, DAQ, timeouts, safe output, feedforward, guard, RT options.
void load_loop(const YAML::Node& n, ServiceConfig& c) {
  check_section(n, "loop", {"clock", "daq", "rt"});
  std::string clock, daq;
  get(n, "loop", "clock", clock);
  if (!clock.empty()) c.loop.clock = parse_clock(clock);
  get(n, "loop", "daq", daq);
  if (daq == "twin") c.loop.daq = LoopSettings::Daq::kTwin;
  else if (daq == "dds") c.loop.daq = LoopSettings::Daq::kDds;
  else if (!daq.empty()) throw std::invalid_argument("loop.daq = '" + daq + "' is unknown (allowed: twin, dds)");
  read_fields(n, "loop", c);
  if (auto r = n["rt"]) {
    check_keys(r, "loop.rt", {"lock_memory", "cpu", "priority", "spin_us"});
    get(r, "loop.rt", "lock_memory", c.loop.rt.lock_memory);
    get(r, "loop.rt", "cpu", c.loop.rt.cpu);
    get(r, "loop.rt", "priority", c.loop.rt.priority);
    get(r, "loop.rt", "spin_us", c.loop.rt.spin_us);
  }
}

void load(const YAML::Node& root, const std::string& where, ServiceConfig& c) {
  if (root.IsNull()) return;
  check_keys(root, where, {"dds", "experiment", "design", "estimator", "twin", "loop"});
  if (auto n = root["dds"]) load_dds(n, c);
  if (auto n = root["experiment"]) load_experiment(n, c);
  if (auto n = root["design"]) load_design(n, c);
  if (auto n = root["estimator"]) load_estimator(n, c);
  if (auto n = root["twin"]) load_twin(n, c);
  if (auto n = root["loop"]) load_loop(n, c);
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
  // The fixed ranges of fields.def.
#define NANOMRAC_FIELD(sec, key, member, unit, range, doc)                                                      \
  if (const std::string m = range_error({#sec "." #key, unit, range, doc, {}}, static_cast<double>(c.member)); !m.empty()) \
    throw std::invalid_argument(m);
#define NANOMRAC_FIELD_IN(sec, sub, key, member, unit, range, doc)                                       \
  if (const std::string m = range_error({#sec "." #sub "." #key, unit, range, doc, {}}, static_cast<double>(c.member)); \
      !m.empty())                                                                                            \
    throw std::invalid_argument(m);
#include "config/fields.def"
#undef NANOMRAC_FIELD
#undef NANOMRAC_FIELD_IN
  range("loop.rt.priority", c.loop.rt.priority, 0, 99);
  range("loop.rt.cpu", c.loop.rt.cpu, -1, 1023);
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
  estimation::validate(c.estimator);
  loop::validate_theta_schedule(c.theta_delay, c.estimator.map_every);
}

void validate_run(const ServiceConfig& c, const loop::RunSpec& run) {
  loop::validate(run, true);
  if (run.clock == LoopSettings::Clock::kLockstep && c.theta_delay < 2 * 200)
    throw std::invalid_argument("clock = lockstep needs estimator.theta_delay >= 400 (configured: " +
                                std::to_string(c.theta_delay) + ")");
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
std::string value(double v) { return num(v); }
std::string value(bool v) { return yes(v); }
std::string value(int v) { return std::to_string(v); }
std::string value(std::uint64_t v) { return std::to_string(v); }

/// The fields.def fields of a section as YAML (its nested mappings after its own keys).
void write_fields(std::string& y, const std::string& section, const ServiceConfig& c) {
#define NANOMRAC_FIELD(sec, key, member, unit, range, doc) \
  if (section == #sec) y += "  " #key ": " + value(c.member) + "\n";
#define NANOMRAC_FIELD_IN(sec, sub, key, member, unit, range, doc)
#include "config/fields.def"
#undef NANOMRAC_FIELD
#undef NANOMRAC_FIELD_IN
  std::string open;
#define NANOMRAC_FIELD(sec, key, member, unit, range, doc)
#define NANOMRAC_FIELD_IN(sec, sub, key, member, unit, range, doc)  \
  if (section == #sec) {                                             \
    if (open != #sub) y += "  " #sub ":\n", open = #sub;             \
    y += "    " #key ": " + value(c.member) + "\n";                  \
  }
#include "config/fields.def"
#undef NANOMRAC_FIELD
#undef NANOMRAC_FIELD_IN
}
}  // namespace

std::string to_yaml(const ServiceConfig& c, const loop::RunSpec& run) {
  const auto& e = c.estimator;
  const auto& l = c.loop;
  std::string y = "# nanomrac configuration (every key; see deploy/configs/ for their meaning)\n";
  y += "dds:\n  domain: " + std::to_string(c.dds.domain) + "\n  transport: " + c.dds.transport +
       "\n  discovery_servers: \"" + c.dds.discovery_servers + "\"\n";
  if (!c.dds.security_dir.empty())
    y += "  security: {dir: \"" + c.dds.security_dir + "\", identity: \"" + c.dds.security_identity + "\"}\n";
  // A change time at or after the end of a limited run never happens (sim::twin_params, the same rule):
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
       "\n  prefilter: " + estimation::to_string(e.prefilter.kind) + "\n  gamma: [" + num(e.law.gamma[0]) + ", " +
       num(e.law.gamma[1]) + ", " + num(e.law.gamma[2]) + "]\n";
  write_fields(y, "estimator", c);
  y += std::string("twin:\n  mode: ") + (c.twin.mode == twin::TwinParams::Mode::kIdeal ? "ideal" : "twin") + "\n";
  write_fields(y, "twin", c);
  y += std::string("loop:\n  clock: ") + to_string(l.clock) + "\n  daq: " + (l.daq == LoopSettings::Daq::kTwin ? "twin" : "dds") +
       "\n";
  write_fields(y, "loop", c);
  y += std::string("  rt:\n    lock_memory: ") + yes(l.rt.lock_memory) + "\n    cpu: " + std::to_string(l.rt.cpu) +
       "\n    priority: " + std::to_string(l.rt.priority) + "\n    spin_us: " + num(l.rt.spin_us) + "\n";
  return y;
}

}  // namespace nanomrac::config
