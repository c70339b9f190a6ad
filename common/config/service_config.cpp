#include "config/service_config.hpp"

#include <array>
#include <cmath>
#include <limits>
#include <optional>
#include <filesystem>
#include <set>
#include <sstream>
#include <stdexcept>
#include <vector>

#include <yaml-cpp/yaml.h>

#include "config/field_codec.hpp"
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
  if (v.size() != 3)
    throw std::invalid_argument(where + "." + key + ": expected 3 numbers" + (*what ? std::string(" ") + what : ""));
  return v;
}

/// A key's value into its field, whatever the field's type (config/field_codec.hpp): an
/// enum from its text, an array from three numbers, anything else as YAML converts it.
template <class Ref>
void read_key(const YAML::Node& n, const std::string& where, const char* key, Ref&& ref) {
  if (!n[key]) return;
  using V = std::remove_cvref_t<decltype(field_value(ref))>;
  if constexpr (ConfigEnum<V>) {
    std::string s;
    get(n, where, key, s);
    set_field(ref, parse_text<V>(where + "." + key, s));
  } else if constexpr (std::is_same_v<V, Triple>) {
    const auto v = triple(n, where, key, "");
    set_field(ref, Triple(v[0], v[1], v[2]));
  } else if constexpr (std::is_same_v<V, std::optional<control::PlantParameters>>) {
    const auto v = triple(n, where, key, "[b0, a1, a0]");
    set_field(ref, V{control::PlantParameters{v[0], v[1], v[2]}});
  } else if constexpr (IsOptional<V>::value) {
    std::string t;
    get(n, where, key, t);
    set_field(ref, V{parse_text<typename IsOptional<V>::Value>(where + "." + key, t)});
  } else {
    V v{};
    get(n, where, key, v);
    set_field(ref, v);
  }
}

/// The keys fields.def declares in a mapping ("loop": its keys and nested mappings;
/// "loop.guard": the nested mapping's keys).
Keys table_keys(const std::string& where) {
  Keys k;
#define NANOMRAC_FIELD(sec, key, ref, unit, range, doc) \
  if (where == #sec) k.insert(#key);
#define NANOMRAC_FIELD_IN(sec, sub, key, ref, unit, range, doc) \
  if (where == #sec) k.insert(#sub);                               \
  if (where == #sec "." #sub) k.insert(#key);
#include "config/fields.def"
  return k;
}

/// The keys of one section, its nested mappings' included (each checked for unknown keys
/// once).
void read_section(const YAML::Node& n, const std::string& where, ServiceConfig& c) {
  check_keys(n, where, table_keys(where));
  Keys checked;
#define NANOMRAC_FIELD(sec, key, ref, unit, range, doc) \
  if (where == #sec) read_key(n, where, #key, ref);
#define NANOMRAC_FIELD_IN(sec, sub, key, ref, unit, range, doc)                                    \
  if (where == #sec && n[#sub]) {                                                                   \
    const YAML::Node m = n[#sub];                                                                   \
    if (checked.insert(#sub).second) check_keys(m, where + "." #sub, table_keys(where + "." #sub)); \
    read_key(m, where + "." #sub, #key, ref);                                                       \
  }
#include "config/fields.def"
}

/// What the dds keys mean together.
void check_dds(const DdsSettings& d) {
  if (d.security_dir.empty() != d.security_identity.empty())
    throw std::invalid_argument("dds.security: give both dir and identity (dir '" + d.security_dir + "', identity '" +
                                d.security_identity + "')");
  if (d.transport != "udp" && d.transport != "shm")
    throw std::invalid_argument("dds.transport = '" + d.transport + "' is unknown (allowed: udp, shm)");
  if (!d.security_dir.empty() && !d.discovery_servers.empty())
    throw std::invalid_argument("dds.security with dds.discovery_servers '" + d.discovery_servers +
                                "': Fast DDS 2.9 cannot authenticate through a discovery server (docs/security.md)");
}

/// The run's preset by name, the error naming `key`.
loop::RunSpec preset_named(const std::string& key, const std::string& name) {
  try {
    return loop::preset(name);
  } catch (const std::invalid_argument&) {
    throw std::invalid_argument(key + " = '" + name +
                                "' is unknown (allowed: payload-step, stationary-1, stationary-2, stationary-3)");
  }
}

/// experiment: the run a one-shot start uses (run_fields.def): the preset, then its keys.
void load_experiment(const YAML::Node& given, ServiceConfig& c) {
  Keys allowed;
#define NANOMRAC_RUN(key, ref, unit, range, doc) allowed.insert(#key);
#define NANOMRAC_RUN_OLD_NAME(old, key) allowed.insert(#old);
#include "config/run_fields.def"
  check_keys(given, "experiment", allowed);
  YAML::Node n = YAML::Clone(given);  // the old names as the new
#define NANOMRAC_RUN(key, ref, unit, range, doc)
#define NANOMRAC_RUN_OLD_NAME(old, key)                                                                   \
  if (n[#old]) {                                                                                          \
    if (n[#key])                                                                                          \
      throw std::invalid_argument("experiment." #old " and experiment." #key " are one key (" #old        \
                                  " its old name): give it once, as " #key);                              \
    n[#key] = n[#old];                                                                                    \
    n.remove(#old);                                                                                       \
  }
#include "config/run_fields.def"
  loop::RunSpec& s = c.run;
  if (n["preset"]) {
    std::string name;
    get(n, "experiment", "preset", name);
    s = preset_named("experiment.preset", name);
  }
#define NANOMRAC_RUN(key, ref, unit, range, doc) \
  if (std::string(#key) != "preset") read_key(n, "experiment", #key, ref);
#include "config/run_fields.def"
  if (n["change_time_s"]) loop::validate_change_time(s);
}

void load(const YAML::Node& root, const std::string& where, ServiceConfig& c) {
  if (root.IsNull()) return;
  check_keys(root, where, {"dds", "experiment", "design", "estimator", "twin", "stage", "loop"});
  for (const char* section : {"dds", "design", "estimator", "twin", "stage", "loop"})
    if (auto n = root[section]) read_section(n, section, c);
  if (auto n = root["experiment"]) load_experiment(n, c);
  check_dds(c.dds);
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

const char* to_string(LoopSettings::Daq d) noexcept { return d == LoopSettings::Daq::kTwin ? "twin" : "dds"; }

LoopSettings::Clock parse_clock(const std::string& s) { return parse_text<LoopSettings::Clock>("loop.clock", s); }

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
  const auto check = [](std::string key, const char* unit, const FieldRange& range, const auto& v) {
    if constexpr (std::is_arithmetic_v<std::remove_cvref_t<decltype(v)>>)
      if (const std::string m = range_error({std::move(key), unit, range, "", {}, {}, false}, static_cast<double>(v));
          !m.empty())
        throw std::invalid_argument(m);
  };
#define NANOMRAC_FIELD(sec, key, ref, unit, range, doc) check(#sec "." #key, unit, range, field_value(ref));
#define NANOMRAC_FIELD_IN(sec, sub, key, ref, unit, range, doc) check(#sec "." #sub "." #key, unit, range, field_value(ref));
#include "config/fields.def"
  try {
    if (!c.stage.surface) throw std::invalid_argument("stage.surface is missing");
    twin::validate(c.stage);
  } catch (const std::invalid_argument& e) {  // the stage's messages name surface.*: say its section
    const std::string m = e.what();
    throw std::invalid_argument(m.rfind("surface.", 0) == 0 ? "stage." + m : m);
  }
  if (c.dds.domain != -1 && (c.dds.domain < 0 || c.dds.domain > 232))
    throw std::invalid_argument("dds.domain = " + std::to_string(c.dds.domain) + " is out of range [0, 232] (or -1)");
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
  check_realtime_daq(c, c.loop.clock, "loop.clock");
}

void check_realtime_daq(const ServiceConfig& c, loop::Clock clock, const std::string& what) {
  if (clock != LoopSettings::Clock::kRealtime || c.loop.daq != LoopSettings::Daq::kDds) return;
  const double period_us = 1e6 / c.estimator.spec.fs;
  if (period_us >= kDdsDaqRealtimeMinPeriodUs) return;
  throw std::invalid_argument(
      what + " = realtime with loop.daq = dds: every sample is a DDS round trip to mrac-plant (about 50 us on "
      "average on an idle 2-core host, with a tail of milliseconds: docs/benchmarks.md), which a realtime period of " +
      control::format_number(period_us) + " us (design.fs = " + control::format_number(c.estimator.spec.fs) +
      " Hz) cannot wait for: a realtime loop over the DDS DAQ needs a period of at least " +
      control::format_number(kDdsDaqRealtimeMinPeriodUs) +
      " us. Use loop.daq = twin (the loop's own twin, or a converter in the loop's process) or clock = lockstep "
      "(paced by the plant service)");
}

void validate_run(const ServiceConfig& c, const loop::RunSpec& run) {
  loop::validate(run, true);
  loop::validate_axes(run, c.stage.axes);
  check_realtime_daq(c, run.clock.value_or(c.loop.clock), "the run's clock");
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
std::string value(const Triple& v) { return "[" + num(v[0]) + ", " + num(v[1]) + ", " + num(v[2]) + "]"; }
std::string value(const std::string& v) {
  std::string q = "\"";
  for (char ch : v) q += (ch == '"' || ch == '\\') ? std::string("\\") + ch : std::string(1, ch);
  return q + "\"";
}
template <ConfigEnum E>
std::string value(E e) {
  return text(e);
}
std::string value(const control::PlantParameters& p) {
  return "[" + num(p.b0) + ", " + num(p.a1) + ", " + num(p.a0) + "]";
}
/// "key: value\n" (nothing for an optional key not given).
template <class V>
std::string line(const char* indent, const char* key, const V& v) {
  if constexpr (IsOptional<V>::value) return v ? line(indent, key, *v) : std::string();
  else return indent + std::string(key) + ": " + value(v) + "\n";
}

/// The keys of a section as YAML (its nested mappings after its own keys).
void write_section(std::string& y, const std::string& section, const ServiceConfig& c) {
  y += section + ":\n";
#define NANOMRAC_FIELD(sec, key, ref, unit, range, doc) \
  if (section == #sec) y += line("  ", #key, field_value(ref));
#define NANOMRAC_FIELD_IN(sec, sub, key, ref, unit, range, doc)
#include "config/fields.def"
  std::string open;
#define NANOMRAC_FIELD(sec, key, ref, unit, range, doc)
#define NANOMRAC_FIELD_IN(sec, sub, key, ref, unit, range, doc)      \
  if (section == #sec) {                                             \
    if (open != #sub) y += "  " #sub ":\n", open = #sub;             \
    y += line("    ", #key, field_value(ref));                       \
  }
#include "config/fields.def"
}
}  // namespace

std::vector<std::pair<std::string, std::string>> run_texts(const loop::RunSpec& s) {
  std::vector<std::pair<std::string, std::string>> out;
  const auto add = [&out](const char* key, const auto& v) {
    using V = std::remove_cvref_t<decltype(v)>;
    if constexpr (std::is_same_v<V, std::string>) out.emplace_back(key, v);
    else if constexpr (IsOptional<V>::value) {
      if (v) out.emplace_back(key, value(*v));
    } else out.emplace_back(key, value(v));
  };
#define NANOMRAC_RUN(key, ref, unit, range, doc) add(#key, field_value(ref));
#include "config/run_fields.def"
  return out;
}

std::string to_yaml(const ServiceConfig& c, const loop::RunSpec& run) {
  std::string y = "# nanomrac configuration (every key: `mrac config keys` says what each means)\n";
  write_section(y, "dds", c);
  // A change time at or after the end of a limited run never happens (sim::twin_params, the same rule):
  // written as never, since parse_service_config refuses it as asked for (validate_change_time).
  loop::RunSpec s = run;
  if (!s.unlimited() && s.change_time_s >= s.duration_s) s.change_time_s = std::numeric_limits<double>::infinity();
  // The preset is not written: every key is, so the run reads back the same from any preset
  // (and a custom run has no preset to name).
  y += "experiment:  # run '" + s.name + "'\n";
#define NANOMRAC_RUN(key, ref, unit, range, doc) \
  if (std::string(#key) != "preset") y += line("  ", #key, field_value(ref));
#include "config/run_fields.def"
  for (const char* section : {"design", "estimator", "twin", "stage", "loop"}) write_section(y, section, c);
  return y;
}

}  // namespace nanomrac::config
