#pragma once
// Test helper over common/config/fields.def: every field of the table moved off its
// default to another valid value (ints + 1, doubles + 0.5, booleans flipped), for the
// round-trip tests of each mapping layer (YAML, DDS, proto).
#include <cstddef>
#include <cstdint>

#include "config/service_config.hpp"

namespace nanomrac::test {

inline int bumped(int v) { return v + 1; }
inline double bumped(double v) { return v + 0.5; }
inline bool bumped(bool v) { return !v; }
inline std::uint64_t bumped(std::uint64_t v) { return v + 1; }

/// Moves every table field of `c` off its value; returns how many fields it moved.
inline std::size_t bump_every_field(config::ServiceConfig& c) {
  std::size_t n = 0;
#define NANOMRAC_FIELD(sec, key, member, unit, range, doc) c.member = bumped(c.member), ++n;
#define NANOMRAC_FIELD_IN(sec, sub, key, member, unit, range, doc) c.member = bumped(c.member), ++n;
#include "config/fields.def"
#undef NANOMRAC_FIELD
#undef NANOMRAC_FIELD_IN
  return n;
}

}  // namespace nanomrac::test
