#include "config/fields.hpp"

#include <cmath>

#include "config/service_config.hpp"
#include "control/mrc_design.hpp"

namespace nanomrac::config {

namespace {
std::string text(double v) { return control::format_number(v); }
std::string text(bool v) { return v ? "true" : "false"; }
std::string text(int v) { return std::to_string(v); }
std::string text(std::uint64_t v) { return std::to_string(v); }
}  // namespace

const std::vector<FieldInfo>& fields() {
  static const ServiceConfig kDefault{};
  static const std::vector<FieldInfo> kFields = {
#define NANOMRAC_FIELD(sec, key, member, unit, range, doc) {#sec "." #key, unit, range, doc, text(kDefault.member)},
#define NANOMRAC_FIELD_IN(sec, sub, key, member, unit, range, doc) \
  {#sec "." #sub "." #key, unit, range, doc, text(kDefault.member)},
#include "config/fields.def"
#undef NANOMRAC_FIELD
#undef NANOMRAC_FIELD_IN
  };
  return kFields;
}

std::string describe(const FieldRange& r) {
  if (r.checked_by) return r.checked_by;
  return std::string(r.lo_open ? "(" : "[") + control::format_number(r.lo) + ", " + control::format_number(r.hi) + "]";
}

std::string range_error(const FieldInfo& f, double v) {
  const FieldRange& r = f.range;
  if (r.checked_by) return {};
  const bool ok = (r.lo_open ? v > r.lo : v >= r.lo) && v <= r.hi;  // false for NaN
  if (ok) return {};
  return f.key + " = " + control::format_number(v) + (*f.unit ? std::string(" ") + f.unit : std::string()) +
         " is out of range " + describe(r);
}

}  // namespace nanomrac::config
