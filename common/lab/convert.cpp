#include "lab/convert.hpp"

#include <climits>
#include <cstdio>
#include <iterator>
#include <random>
#include <cmath>
#include <numbers>
#include <stdexcept>
#include <utility>

#include <google/protobuf/descriptor.h>
#include <google/protobuf/reflection.h>

#include "config/field_codec.hpp"
#include "control/mrc_design.hpp"

namespace nanomrac::lab {

namespace pb = google::protobuf;

namespace {

std::string fmt(double v) { return control::format_number(v); }

// Re-throws a domain validation error with the request's path in front.
template <typename F>
auto with_path(const std::string& path, F&& f) {
  try {
    return f();
  } catch (const std::invalid_argument& e) {
    throw std::invalid_argument(path + "." + e.what());
  }
}

void check_value(const pb::Message& m, const pb::FieldDescriptor* f, int index, const std::string& where) {
  const pb::Reflection* r = m.GetReflection();
  switch (f->cpp_type()) {
    case pb::FieldDescriptor::CPPTYPE_DOUBLE: {
      const double v = index < 0 ? r->GetDouble(m, f) : r->GetRepeatedDouble(m, f, index);
      if (!std::isfinite(v)) throw std::invalid_argument(where + " = " + fmt(v) + " is not a finite number");
      break;
    }
    case pb::FieldDescriptor::CPPTYPE_FLOAT: {
      const float v = index < 0 ? r->GetFloat(m, f) : r->GetRepeatedFloat(m, f, index);
      if (!std::isfinite(v)) throw std::invalid_argument(where + " = " + fmt(v) + " is not a finite number");
      break;
    }
    case pb::FieldDescriptor::CPPTYPE_ENUM: {
      const int v = index < 0 ? r->GetEnumValue(m, f) : r->GetRepeatedEnumValue(m, f, index);
      if (!f->enum_type()->FindValueByNumber(v)) {
        std::string allowed;
        for (int i = 0; i < f->enum_type()->value_count(); ++i)
          allowed += (i ? ", " : "") + f->enum_type()->value(i)->name();
        throw std::invalid_argument(where + " = " + std::to_string(v) + " is not a known " + f->enum_type()->name() +
                                    " (allowed: " + allowed + ")");
      }
      break;
    }
    case pb::FieldDescriptor::CPPTYPE_MESSAGE:
      check_fields(index < 0 ? r->GetMessage(m, f) : r->GetRepeatedMessage(m, f, index), where);
      break;
    default:
      break;
  }
}

}  // namespace

void check_fields(const pb::Message& m, const std::string& path) {
  const pb::Reflection* r = m.GetReflection();
  std::vector<const pb::FieldDescriptor*> fields;
  r->ListFields(m, &fields);  // set fields only (defaults are valid)
  for (const auto* f : fields) {
    const std::string where = path.empty() ? f->name() : path + "." + f->name();
    if (f->is_repeated()) {
      for (int i = 0; i < r->FieldSize(m, f); ++i) check_value(m, f, i, where + "[" + std::to_string(i) + "]");
    } else {
      check_value(m, f, -1, where);
    }
  }
  if (!r->GetUnknownFields(m).empty())
    throw std::invalid_argument(path + ": fields unknown to nanomrac.lab.v1 (a newer client?)");
}

config::LoopSettings::Clock from_proto(v1::ClockMode c) {
  return config::from_wire_number<config::LoopSettings::Clock>("clock", c).value_or(config::LoopSettings::Clock::kLockstep);
}

v1::ClockMode to_proto(config::LoopSettings::Clock c) { return static_cast<v1::ClockMode>(config::wire_number(c)); }

namespace {
// A repeated field of three numbers into a Triple field (empty: left as it is).
void read_triple(config::Triple& out, const pb::RepeatedField<double>& v, const std::string& path) {
  if (v.empty()) return;
  if (v.size() != 3)
    throw std::invalid_argument(path + ": " + std::to_string(v.size()) + " values given, 3 expected");
  out = config::Triple(v[0], v[1], v[2]);
}

// A proto settings message's field into its key: an optional one when present, a repeated
// one when not empty, an enum unless UNSPECIFIED (config/field_codec.hpp).
template <class Ref, class Msg, class Get>
void read_proto(Ref&& ref, const Msg& s, Get get, bool present, const std::string& path) {
  if (!present) return;
  using V = std::remove_cvref_t<decltype(config::field_value(ref))>;
  if constexpr (std::is_same_v<V, config::Triple>) {
    read_triple(ref, get(s), path);
  } else if constexpr (std::is_same_v<V, std::optional<control::PlantParameters>>) {
    const auto& p = get(s);  // present: given, even as zeros (which loop::validate refuses)
    config::set_field(ref, V{control::PlantParameters{p.b0(), p.a1(), p.a0()}});
  } else {
    config::from_wire(ref, get(s), path);
  }
}
// A key's value into a proto settings message: a Triple as three repeated values.
template <class Msg, class V, class Add, class Set, class Mutable>
void write_proto(Msg* x, const V& v, Add add, Set set, Mutable mut) {
  if constexpr (std::is_same_v<V, config::Triple>) {
    for (int i = 0; i < 3; ++i) add(x, v[i]);
  } else if constexpr (std::is_same_v<V, std::optional<control::PlantParameters>>) {
    if (!v) return;  // not given: not set
    auto* p = mut(x);
    p->set_b0(v->b0);
    p->set_a1(v->a1);
    p->set_a0(v->a0);
  } else if constexpr (config::IsOptional<V>::value) {
    if (v) set(x, *v);  // not given: UNSPECIFIED
  } else {
    set(x, v);
  }
}
}  // namespace

// The proto's presence decides: an unset field is the key's default (not base's), so that a
// request says the whole configuration; the local keys (this process's DDS and RT thread) and
// the run stay base's.
config::ServiceConfig from_proto(const v1::Configuration& m, const std::string& path, const config::ServiceConfig& base) {
  check_fields(m, path);
  config::ServiceConfig c{};
  c.run = base.run;
#define NANOMRAC_PRESENT(s, key) \
  [](const auto& x) { if constexpr (requires { x.has_##key(); }) return x.has_##key(); \
                      else if constexpr (requires { x.key##_size(); }) return x.key##_size() != 0; \
                      else if constexpr (requires { x.key().empty(); }) return !x.key().empty(); \
                      else return static_cast<int>(x.key()) != 0; }(s)
#define NANOMRAC_FIELD(sec, key, ref, unit, range, doc) \
  read_proto(ref, m.sec(), [](const auto& x) -> decltype(auto) { return x.key(); }, NANOMRAC_PRESENT(m.sec(), key), \
             path + "." #sec "." #key);
#define NANOMRAC_FIELD_IN(sec, sub, key, ref, unit, range, doc)                                                    \
  read_proto(ref, m.sec().sub(), [](const auto& x) -> decltype(auto) { return x.key(); },                          \
             NANOMRAC_PRESENT(m.sec().sub(), key), path + "." #sec "." #sub "." #key);
#define NANOMRAC_LOCAL(sec, key, ref, unit, range, doc) \
  {                                                      \
    const auto& from = [&](const config::ServiceConfig& c) -> const auto& { return ref; }(base); \
    config::set_field(ref, from);                                                              \
  }
#define NANOMRAC_LOCAL_IN(sec, sub, key, ref, unit, range, doc) NANOMRAC_LOCAL(sec, key, ref, unit, range, doc)
#include "config/fields.def"
  with_path(path, [&] {
    config::validate(c);
    return 0;
  });
  return c;
}

v1::Configuration to_proto(const config::ServiceConfig& c, std::uint64_t config_id) {
  v1::Configuration m;
  m.set_config_id(config_id);
#define NANOMRAC_PUT(s, key, ref)                                                                              \
  write_proto(                                                                                                 \
      s, config::field_value(ref), [](auto* x, double g) { x->add_##key(g); },                                 \
      [](auto* x, const auto& v) { x->set_##key(config::to_wire<std::remove_cvref_t<decltype(x->key())>>(v)); }, \
      [](auto* x) { return x->mutable_##key(); })
#define NANOMRAC_FIELD(sec, key, ref, unit, range, doc) NANOMRAC_PUT(m.mutable_##sec(), key, ref);
#define NANOMRAC_FIELD_IN(sec, sub, key, ref, unit, range, doc) NANOMRAC_PUT(m.mutable_##sec()->mutable_##sub(), key, ref);
#define NANOMRAC_LOCAL(sec, key, ref, unit, range, doc)
#define NANOMRAC_LOCAL_IN(sec, sub, key, ref, unit, range, doc)
#include "config/fields.def"
  return m;
}

// A run: the preset (default payload-step), then the keys of run_fields.def that are set
// (the same names as the YAML's experiment keys), then no_payload_change.
loop::RunSpec from_proto(const v1::RunSpec& m, const std::string& path) {
  check_fields(m, path);
  loop::RunSpec s;
  try {
    s = loop::preset(m.preset().empty() ? "payload-step" : m.preset());
  } catch (const std::invalid_argument&) {
    throw std::invalid_argument(path + ".preset = '" + m.preset() +
                                "' is unknown (allowed: payload-step, stationary-1, stationary-2, stationary-3)");
  }
  if (m.has_change_time_s() && m.no_payload_change())
    throw std::invalid_argument(path + ".change_time_s and " + path + ".no_payload_change are both set: choose one");
#define NANOMRAC_RUN(key, ref, unit, range, doc)                                                        \
  if (std::string(#key) != "preset")                                                                    \
    read_proto(ref, m, [](const auto& x) -> decltype(auto) { return x.key(); }, NANOMRAC_PRESENT(m, key), \
               path + "." #key);
#include "config/run_fields.def"
  if (m.no_payload_change()) s.change_time_s = std::numeric_limits<double>::infinity();
  try {
    loop::validate(s, /*allow_unlimited=*/true);
    if (m.has_change_time_s()) loop::validate_change_time(s);
  } catch (const std::invalid_argument& e) {
    // loop::validate names the YAML's keys (experiment.KEY), which are the proto's.
    const std::string what = e.what(), yaml = "experiment.";
    throw std::invalid_argument(what.rfind(yaml, 0) == 0 ? path + "." + what.substr(yaml.size()) : path + ": " + what);
  }
  return s;
}

v1::RunSpec to_proto(const loop::RunSpec& s) {
  v1::RunSpec m;
#define NANOMRAC_RUN(key, ref, unit, range, doc) NANOMRAC_PUT(&m, key, ref);
#include "config/run_fields.def"
  if (!std::isfinite(s.change_time_s)) {  // never: said by the flag (a client's JSON has no infinity)
    m.clear_change_time_s();
    m.set_no_payload_change(true);
  }
  return m;
}

#undef NANOMRAC_PUT
#undef NANOMRAC_PRESENT

v1::DesignReport to_proto(const design::DesignQuery& q, const design::DesignAnalysis& a, int bode_points,
                          double bode_min_hz, double bode_max_hz) {
  v1::DesignReport r;
  r.mutable_plant()->set_b0(q.plant.b0);
  r.mutable_plant()->set_a1(q.plant.a1);
  r.mutable_plant()->set_a0(q.plant.a0);
  r.mutable_design()->set_fc(q.fc_hz);
  r.mutable_design()->set_fm(q.fm_hz);
  r.mutable_design()->set_fl(q.fl_hz);
  r.mutable_design()->set_fs(q.fs_hz);
  const auto& t = a.design.theta;
  for (double v : t.theta1) r.mutable_theta()->add_theta1(v);
  for (double v : t.theta2) r.mutable_theta()->add_theta2(v);
  r.mutable_theta()->set_theta3(t.theta3);
  r.mutable_theta()->set_c0(t.c0);
  const auto& rep = a.report;
  if (rep.s_bandwidth_hz) r.set_s_bandwidth_hz(*rep.s_bandwidth_hz);
  r.mutable_s_peak()->set_value(rep.s_peak.value);
  r.mutable_s_peak()->set_f_hz(rep.s_peak.f_hz);
  if (rep.t_bandwidth_hz) r.set_t_bandwidth_hz(*rep.t_bandwidth_hz);
  r.mutable_t_peak()->set_value(rep.t_peak.value);
  r.mutable_t_peak()->set_f_hz(rep.t_peak.f_hz);
  r.set_max_relative_deviation_from_wm(rep.max_relative_deviation_from_wm);
  r.set_stable(rep.stable);
  for (const auto& p : rep.closed_loop_poles) {
    r.add_closed_loop_poles_re(p.real());
    r.add_closed_loop_poles_im(p.imag());
  }
  r.mutable_robustness()->set_margin(rep.robustness.value);
  r.mutable_robustness()->set_margin_hz(rep.robustness.f_hz);
  r.mutable_robustness()->set_satisfied(rep.robustness_satisfied);
  r.mutable_robustness_with_payload_change()->set_margin(a.payload_report.robustness.value);
  r.mutable_robustness_with_payload_change()->set_margin_hz(a.payload_report.robustness.f_hz);
  r.mutable_robustness_with_payload_change()->set_satisfied(a.payload_report.robustness_satisfied);
  r.set_sylvester_relative_residual(a.design.residual);
  r.set_sylvester_condition_number(a.design.condition);
  if (bode_points > 0) {
    const double hi = bode_max_hz > 0.0 ? bode_max_hz : q.fs_hz / 2.0;
    constexpr double kDeg = 180.0 / std::numbers::pi;
    for (const auto& b : design::bode(a, bode_min_hz, hi, bode_points)) {
      auto* p = r.add_bode();
      p->set_f_hz(b.f_hz);
      p->set_t_mag(std::abs(b.T));
      p->set_t_phase_deg(std::arg(b.T) * kDeg);
      p->set_s_mag(std::abs(b.S));
      p->set_s_phase_deg(std::arg(b.S) * kDeg);
      p->set_wm_mag(std::abs(b.Wm));
      p->set_wm_phase_deg(std::arg(b.Wm) * kDeg);
    }
  }
  return r;
}

bool names_latest_run(const std::string& name) { return name == "runs/current" || name == "runs/latest"; }

std::uint64_t parse_run_name(const std::string& name, const std::string& field) {
  if (name.empty() || names_latest_run(name)) return 0;
  const std::string prefix = "runs/";
  const auto bad = [&] {
    return std::invalid_argument(field + " = '" + name +
                                 "' is not a run name (expected runs/{run_id}, a bare run id, runs/latest or runs/current)");
  };
  // A bare id (what listings print) names the same run as runs/{id}.
  const std::size_t from = name.rfind(prefix, 0) == 0 ? prefix.size() : 0;
  if (name.size() == from || name.size() > from + 20) throw bad();
  std::uint64_t id = 0;
  for (std::size_t i = from; i < name.size(); ++i) {
    if (name[i] < '0' || name[i] > '9') throw bad();
    const std::uint64_t d = static_cast<std::uint64_t>(name[i] - '0');
    if (id > (UINT64_MAX - d) / 10) throw bad();
    id = id * 10 + d;
  }
  if (id == 0) throw bad();
  return id;
}

std::string run_name(std::uint64_t run_id) { return "runs/" + std::to_string(run_id); }

std::string random_hex_id() {
  std::random_device rd;  // /dev/urandom
  char b[33];
  std::snprintf(b, sizeof b, "%08x%08x%08x%08x", rd(), rd(), rd(), rd());
  return b;
}

const char* status_code_name(int code) noexcept {
  static const char* const kNames[] = {"OK", "CANCELLED", "UNKNOWN", "INVALID_ARGUMENT", "DEADLINE_EXCEEDED",
                                       "NOT_FOUND", "ALREADY_EXISTS", "PERMISSION_DENIED", "RESOURCE_EXHAUSTED",
                                       "FAILED_PRECONDITION", "ABORTED", "OUT_OF_RANGE", "UNIMPLEMENTED", "INTERNAL",
                                       "UNAVAILABLE", "DATA_LOSS", "UNAUTHENTICATED"};
  return code >= 0 && code < static_cast<int>(std::size(kNames)) ? kNames[code] : "UNKNOWN";
}

}  // namespace nanomrac::lab
