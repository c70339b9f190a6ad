#include "config/fields.hpp"

#include <array>
#include <cmath>
#include <optional>
#include <type_traits>

#include "config/field_codec.hpp"
#include "config/service_config.hpp"
#include "control/mrc_design.hpp"

namespace nanomrac::config {

namespace {
std::string text_of(double v) { return control::format_number(v); }
std::string text_of(bool v) { return v ? "true" : "false"; }
std::string text_of(int v) { return std::to_string(v); }
std::string text_of(std::uint64_t v) { return std::to_string(v); }
std::string text_of(const std::string& v) { return v.empty() ? "\"\"" : v; }
// "[a, b, c]", appended in place (GCC 12's -Wrestrict misfires on "literal" + std::string&&).
std::string bracketed(double a, double b, double c) {
  std::string s = "[";
  s.append(text_of(a)).append(", ").append(text_of(b)).append(", ").append(text_of(c)).append("]");
  return s;
}
std::string text_of(const Triple& v) { return bracketed(v[0], v[1], v[2]); }
template <ConfigEnum E>
std::string text_of(E e) {
  return text(e);
}
std::string text_of(const std::optional<control::PlantParameters>& p) {
  return p ? bracketed(p->b0, p->a1, p->a0) : "(from the scale)";
}
template <ConfigEnum E>
std::string text_of(const std::optional<E>& e) {
  return e ? text(*e) : "(loop.clock)";
}

template <class V>
FieldInfo info(std::string key, const char* unit, FieldRange range, const char* doc, const V& def, bool local) {
  std::string range_text;
  using E = typename IsOptional<V>::Value;  // optional<E>: E
  if constexpr (ConfigEnum<E>) {
    for (E e : Enumerators<E>::kAll) range_text += (range_text.empty() ? "" : " | ") + std::string(text(e));
  } else {
    range_text = describe(range);
  }
  return {std::move(key), unit, range, doc, text_of(def), std::move(range_text), local};
}
}  // namespace

const std::vector<FieldInfo>& fields() {
  static const ServiceConfig c{};
  static const loop::RunSpec s{};
  static const std::vector<FieldInfo> kFields = {
#define NANOMRAC_FIELD(sec, key, ref, unit, range, doc) info(#sec "." #key, unit, range, doc, field_value(ref), false),
#define NANOMRAC_FIELD_IN(sec, sub, key, ref, unit, range, doc) \
  info(#sec "." #sub "." #key, unit, range, doc, field_value(ref), false),
#define NANOMRAC_LOCAL(sec, key, ref, unit, range, doc) info(#sec "." #key, unit, range, doc, field_value(ref), true),
#define NANOMRAC_LOCAL_IN(sec, sub, key, ref, unit, range, doc) \
  info(#sec "." #sub "." #key, unit, range, doc, field_value(ref), true),
#include "config/fields.def"
#define NANOMRAC_RUN(key, ref, unit, range, doc) info("experiment." #key, unit, range, doc, field_value(ref), false),
#include "config/run_fields.def"
  };
  return kFields;
}

std::string describe(const FieldRange& r) {
  if (r.checked_by) return r.checked_by;
  return std::string(r.lo_open ? "(" : "[") + control::format_number(r.lo) + ", " + control::format_number(r.hi) + "]";
}

std::string range_error(const FieldInfo& f, double v) {
  const FieldRange& r = f.range;
  if (r.checked_by || r.one_of) return {};
  const bool ok = (r.lo_open ? v > r.lo : v >= r.lo) && v <= r.hi;  // false for NaN
  if (ok) return {};
  return f.key + " = " + control::format_number(v) + (*f.unit ? std::string(" ") + f.unit : std::string()) +
         " is out of range " + describe(r);
}

}  // namespace nanomrac::config
