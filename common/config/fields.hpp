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
  bool one_of = false;               // an enum: one of its enumerators (config/enums.hpp)
};

#define NANOMRAC_CLOSED(lo, hi) (::nanomrac::config::FieldRange{lo, hi, false, nullptr})
#define NANOMRAC_ABOVE(lo, hi) (::nanomrac::config::FieldRange{lo, hi, true, nullptr})
#define NANOMRAC_CHECKED_BY(what) (::nanomrac::config::FieldRange{0, 0, false, what})
#define NANOMRAC_ONE_OF (::nanomrac::config::FieldRange{0, 0, false, nullptr, true})

struct FieldInfo {
  std::string key;  // section.key or section.sub.key
  const char* unit;
  FieldRange range;
  const char* doc;
  std::string default_value;  // the value of a default ServiceConfig, as YAML writes it
  std::string range_text;     // describe(range), or an enum's enumerators ("a | b")
  bool local = false;         // this process's own (NANOMRAC_LOCAL): not on any wire
};

/// Every field of fields.def, in its order.
const std::vector<FieldInfo>& fields();

/// "[lo, hi]" or "(lo, hi]" (the numbers as format_number writes them), or checked_by
/// (an enum's range is its FieldInfo's range_text).
std::string describe(const FieldRange& r);

/// "key = v unit is out of range [lo, hi]" when v is outside a fixed range (or not a
/// number), else "".
std::string range_error(const FieldInfo& f, double v);

}  // namespace nanomrac::config
