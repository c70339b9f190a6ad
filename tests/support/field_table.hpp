#pragma once
// Test helper over common/config/fields.def: every key of the table moved off its default
// to another valid value (ints + 1, doubles x 1.5 + 0.001 — within every range of a fraction,
// a coupling or a duty that + 0.5 would leave —, booleans flipped, an enum to its next
// enumerator, each of three numbers + 0.5, the local texts to valid others), for the
// round-trip tests of each mapping layer (YAML, DDS, proto).
#include <cstddef>
#include <cstdint>
#include <iterator>
#include <string>

#include "config/field_codec.hpp"
#include "config/service_config.hpp"
#include "loop/run_spec.hpp"

namespace nanomrac::test {

inline int bumped(int v) { return v + 1; }
inline double bumped(double v) { return v * 1.5 + 0.001; }
inline bool bumped(bool v) { return !v; }
inline std::uint64_t bumped(std::uint64_t v) { return v + 1; }
inline config::Triple bumped(const config::Triple& v) { return v + config::Triple(0.5, 0.5, 0.5); }
template <config::ConfigEnum E>
E bumped(E e) {
  constexpr auto& all = config::Enumerators<E>::kAll;
  const int n = static_cast<int>(std::size(all));
  return all[config::wire_number(e) % n];  // the next enumerator (position wire_number), cyclic
}
inline std::optional<control::PlantParameters> bumped(const std::optional<control::PlantParameters>& p) {
  return p ? control::PlantParameters{p->b0 * 1.5, p->a1 * 1.5, p->a0 * 1.5} : control::table1::kWithPayload;
}
template <config::ConfigEnum E>
std::optional<E> bumped(const std::optional<E>& e) {
  return e ? bumped(*e) : config::Enumerators<E>::kAll[0];
}
/// The local texts: the shared-memory transport and a security pair (a discovery server
/// with security is refused, so dds.discovery_servers stays: bump_every_field does not count it).
inline std::string bumped(const std::string& v) {
  if (v == "udp") return "shm";
  if (v == "payload-step") return "stationary-1";  // a run's preset (its name on the DDS wire)
  return v;
}

/// The value of a fields.def ref for the configuration `cfg` (the ref names `c`).
#define NANOMRAC_TEST_VALUE(cfg, ref) \
  [&](const ::nanomrac::config::ServiceConfig& c) { return ::nanomrac::config::field_value(ref); }(cfg)

/// Moves every table key of `c` off its value; returns how many it moved.
inline std::size_t bump_every_field(config::ServiceConfig& c) {
  std::size_t n = 0;
  c.dds.security_dir = "pki";
  c.dds.security_identity = "loop";
  const auto bump = [&n](auto&& ref) {
    const auto before = config::field_value(ref);
    config::set_field(ref, bumped(config::field_value(ref)));
    if (!(config::field_value(ref) == before)) ++n;
  };
#define NANOMRAC_FIELD(sec, key, ref, unit, range, doc) \
  if (std::string(#sec "." #key) != "dds.discovery_servers") bump(ref);
#define NANOMRAC_FIELD_IN(sec, sub, key, ref, unit, range, doc) \
  if (std::string(#sec "." #sub "." #key).rfind("dds.security.", 0) != 0) bump(ref); else ++n;
#include "config/fields.def"
  return n;
}

/// The value of a run_fields.def ref for the run `run` (the ref names `s`).
#define NANOMRAC_TEST_RUN_VALUE(run, ref) \
  [&](const ::nanomrac::loop::RunSpec& s) { return ::nanomrac::config::field_value(ref); }(run)

/// Moves every run key of `s` off its value (the preset too unless keep_preset); returns how
/// many it moved.
inline std::size_t bump_every_run_key(loop::RunSpec& s, bool keep_preset) {
  std::size_t n = 0;
  const auto bump = [&n](auto&& ref) {
    const auto before = config::field_value(ref);
    config::set_field(ref, bumped(config::field_value(ref)));
    if (!(config::field_value(ref) == before)) ++n;
  };
#define NANOMRAC_RUN(key, ref, unit, range, doc) \
  if (!keep_preset || std::string(#key) != "preset") bump(ref);
#include "config/run_fields.def"
  return n;
}

}  // namespace nanomrac::test
