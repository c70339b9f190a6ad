#pragma once
// The configuration's field table (fields.def) as data: what `mrac config keys` lists (and
// docs/configuration.md shows, checked equal by a test) and what config::validate checks
// the ranges of. The mappings expand fields.def directly.
#include <cstdint>
#include <string>
#include <vector>

namespace nanomrac::config {

struct FieldRange {
  double lo = 0, hi = 0;
  bool lo_open = false;
  const char* checked_by = nullptr;  // non-null: not a fixed range, checked where this says
};

#define NANOMRAC_CLOSED(lo, hi) ::nanomrac::config::FieldRange{lo, hi, false, nullptr}
#define NANOMRAC_ABOVE(lo, hi) ::nanomrac::config::FieldRange{lo, hi, true, nullptr}
#define NANOMRAC_CHECKED_BY(what) ::nanomrac::config::FieldRange{0, 0, false, what}

struct FieldInfo {
  std::string key;  // section.key or section.sub.key
  const char* unit;
  FieldRange range;
  const char* doc;
  std::string default_value;  // the value of a default ServiceConfig, as YAML writes it
};

/// Every field of fields.def, in its order.
const std::vector<FieldInfo>& fields();

/// "[lo, hi]" or "(lo, hi]" (the numbers as format_number writes them), or checked_by.
std::string describe(const FieldRange& r);

/// "key = v unit is out of range [lo, hi]" when v is outside a fixed range (or not a
/// number), else "".
std::string range_error(const FieldInfo& f, double v);

// The wire's integer types for the domain's int fields (counts and milliseconds are
// unsigned on the wire, ints in the domain); everything else as it is.
inline std::uint32_t to_wire(int v) { return static_cast<std::uint32_t>(v); }
inline double to_wire(double v) { return v; }
inline bool to_wire(bool v) { return v; }
inline std::uint64_t to_wire(std::uint64_t v) { return v; }
inline void from_wire(int& m, std::uint32_t v) { m = static_cast<int>(v); }  // beyond INT_MAX: negative, refused by validate
inline void from_wire(double& m, double v) { m = v; }
inline void from_wire(bool& m, bool v) { m = v; }
inline void from_wire(std::uint64_t& m, std::uint64_t v) { m = v; }

}  // namespace nanomrac::config
