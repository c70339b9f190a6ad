// Wire bytes <-> generated types, JSON and CSV for every struct of idl/nanomrac.idl (see
// json.hpp). From the lists kept elsewhere, each in one place: the structs
// (NANOMRAC_IDL_STRUCTS, dds/idl_types.hpp) and the topics (dds/topics.def); and here each
// struct's fields (fields(): the JSON object, and flattened, the CSV columns and values).
#include "dds/json.hpp"

#include <algorithm>
#include <array>
#include <charconv>
#include <cmath>
#include <cstring>
#include <limits>
#include <map>
#include <ostream>
#include <stdexcept>
#include <string_view>
#include <type_traits>

#include <fastcdr/exceptions/Exception.h>
#include <fastrtps/rtps/common/SerializedPayload.h>

#include "dds/topics.hpp"
#include "dds/idl_types.hpp"

namespace nanomrac::dds {
namespace {

// ---- the one table of types: every struct of the IDL, in IDL order (dds/idl_types.hpp) ----
template <typename T>
struct Traits {
  using PubSub = typename PubSubOf<T>::type;
};

/// The generated PubSubType of T. serialize/deserialize/getSerializedSizeProvider touch
/// no member of it, so one instance serves every thread.
template <typename T>
typename Traits<T>::PubSub& pubsub() {
  static typename Traits<T>::PubSub p;
  return p;
}

// ---- enums: their IDL names (the enumerator lists generated from the IDL) ----
#define NANOMRAC_ENUMERATOR(e) \
  case msg::e:                 \
    return #e;
#define NANOMRAC_ENUM_NAME(E)                          \
  const char* enum_name(msg::E v) noexcept {           \
    switch (v) { NANOMRAC_IDL_ENUMERATORS_##E(NANOMRAC_ENUMERATOR) } \
    return nullptr;                                    \
  }
NANOMRAC_IDL_ENUMS(NANOMRAC_ENUM_NAME)
#undef NANOMRAC_ENUM_NAME
#undef NANOMRAC_ENUMERATOR

// ---- each struct's fields, in IDL order (generated from the IDL): v("name", m.name()) ----
#define NANOMRAC_FIELDS_DECL(T) \
  template <class V>            \
  void fields(const msg::T& m, V& v);
NANOMRAC_IDL_STRUCTS(NANOMRAC_FIELDS_DECL)
#undef NANOMRAC_FIELDS_DECL

#define NANOMRAC_FIELD_VISIT(name) v(#name, m.name());
#define NANOMRAC_FIELDS_DEF(T)                \
  template <class V>                          \
  void fields(const msg::T& m, V& v) {        \
    NANOMRAC_IDL_FIELDS_##T(NANOMRAC_FIELD_VISIT) \
  }
NANOMRAC_IDL_STRUCTS(NANOMRAC_FIELDS_DEF)
#undef NANOMRAC_FIELDS_DEF
#undef NANOMRAC_FIELD_VISIT

// ---- field kinds ----
template <typename T>
inline constexpr bool is_std_array = false;
template <typename T, std::size_t N>
inline constexpr bool is_std_array<std::array<T, N>> = true;

template <typename T>
inline constexpr bool is_fixed_string = false;
template <std::size_t N>
inline constexpr bool is_fixed_string<eprosima::fastrtps::fixed_string<N>> = true;

/// A value that is one JSON scalar / one CSV cell (the rest: arrays and structs).
template <typename T>
inline constexpr bool is_leaf = std::is_arithmetic_v<T> || std::is_enum_v<T> || is_fixed_string<T>;

/// s with every byte that does not start a valid UTF-8 sequence (RFC 3629: no overlong
/// forms, no surrogates, <= U+10FFFF) replaced by U+FFFD.
std::string valid_utf8(const char* s) {
  const std::size_t n = std::strlen(s);
  const auto* p = reinterpret_cast<const unsigned char*>(s);
  if (std::all_of(p, p + n, [](unsigned char c) { return c < 0x80; })) return std::string(s, n);
  std::string out;
  out.reserve(n + 8);
  for (std::size_t i = 0; i < n;) {
    const unsigned c = p[i];
    std::size_t len = 0;
    std::uint32_t cp = 0, min = 0;
    if (c < 0x80) {
      out += static_cast<char>(c);
      ++i;
      continue;
    }
    if ((c & 0xE0) == 0xC0) {
      len = 2, cp = c & 0x1F, min = 0x80;
    } else if ((c & 0xF0) == 0xE0) {
      len = 3, cp = c & 0x0F, min = 0x800;
    } else if ((c & 0xF8) == 0xF0) {
      len = 4, cp = c & 0x07, min = 0x10000;
    }
    bool ok = len != 0 && i + len <= n;
    for (std::size_t k = 1; ok && k < len; ++k) {
      ok = (p[i + k] & 0xC0) == 0x80;
      cp = (cp << 6) | (p[i + k] & 0x3F);
    }
    ok = ok && cp >= min && cp <= 0x10FFFF && (cp < 0xD800 || cp > 0xDFFF);
    if (ok) {
      out.append(s + i, len);
      i += len;
    } else {
      out += "\xEF\xBF\xBD";
      ++i;
    }
  }
  return out;
}

// ---- JSON ----
template <typename T>
nlohmann::json json_value(const T& x) {
  if constexpr (std::is_enum_v<T>) {
    if (const char* name = enum_name(x)) return name;
    return static_cast<std::underlying_type_t<T>>(x);
  } else if constexpr (is_fixed_string<T>) {
    return valid_utf8(x.c_str());
  } else if constexpr (std::is_arithmetic_v<T>) {
    return x;  // bool, unsigned integers, double (NaN / Inf kept: dump() writes null)
  } else if constexpr (is_std_array<T>) {
    nlohmann::json a = nlohmann::json::array();
    a.get_ref<nlohmann::json::array_t&>().reserve(x.size());
    for (const auto& e : x) a.push_back(json_value(e));
    return a;
  } else {
    return to_json(x);  // a nested struct
  }
}

template <typename T>
nlohmann::json object_of(const T& m) {
  nlohmann::json j = nlohmann::json::object();
  auto v = [&j](const char* name, const auto& x) { j[name] = json_value(x); };
  fields(m, v);
  return j;
}

// ---- CSV ----
void put_double(std::string& s, double d) {
  if (std::isnan(d)) {
    s += "nan";
  } else if (std::isinf(d)) {
    s += d < 0 ? "-inf" : "inf";
  } else {
    std::array<char, 32> buf{};
    const auto r = std::to_chars(buf.data(), buf.data() + buf.size(), d);  // shortest round trip
    s.append(buf.data(), r.ptr);
  }
}

void put_uint(std::string& s, std::uint64_t x) {
  std::array<char, 24> buf{};
  const auto r = std::to_chars(buf.data(), buf.data() + buf.size(), x);
  s.append(buf.data(), r.ptr);
}

/// RFC 4180: quoted (with "" for ") when it holds a comma, a quote, CR or LF.
void put_text(std::string& s, const std::string& t) {
  if (t.find_first_of(",\"\r\n") == std::string::npos) {
    s += t;
    return;
  }
  s += '"';
  for (const char c : t) {
    if (c == '"') s += '"';
    s += c;
  }
  s += '"';
}

template <typename T>
void put_cell(std::string& s, const T& x) {
  if constexpr (std::is_enum_v<T>) {
    if (const char* name = enum_name(x)) {
      s += name;
    } else {
      put_uint(s, static_cast<std::underlying_type_t<T>>(x));
    }
  } else if constexpr (is_fixed_string<T>) {
    put_text(s, valid_utf8(x.c_str()));
  } else if constexpr (std::is_same_v<T, bool>) {
    s += x ? "true" : "false";
  } else if constexpr (std::is_floating_point_v<T>) {
    put_double(s, x);
  } else {
    static_assert(std::is_unsigned_v<T>, "the IDL has unsigned integers only");
    put_uint(s, x);
  }
}

/// Walks x depth first in IDL order, calling leaf(name, value) for every scalar with its
/// flattened name (prefix.field, name[i]); `name` holds the prefix on entry and on return.
template <typename T, typename Leaf>
void flatten(std::string& name, const T& x, Leaf& leaf) {
  const std::size_t len = name.size();
  if constexpr (is_leaf<T>) {
    leaf(name, x);
  } else if constexpr (is_std_array<T>) {
    for (std::size_t i = 0; i < x.size(); ++i) {
      name += '[';
      name += std::to_string(i);
      name += ']';
      flatten(name, x[i], leaf);
      name.resize(len);
    }
  } else {
    auto v = [&](const char* field, const auto& sub) {
      if (len != 0) name += '.';
      name += field;
      flatten(name, sub, leaf);
      name.resize(len);
    };
    fields(x, v);
  }
}

const std::vector<std::string> kSampleColumns{"log_time_ns", "publish_time_ns", "run_id", "block_seq", "k", "r",
                                              "y_m",         "y",               "u",      "flags",     "theta_sequence"};

/// ControllerParams in CSV: one row per valid slot, the slot's fields (unprefixed) in place
/// of `slots`, `count` left out (visit(name, value) for each cell of row i, in IDL order).
template <typename Leaf>
void slot_row(const msg::ControllerParams& m, std::size_t i, Leaf& leaf) {
  std::string name;
  auto v = [&](const char* field, const auto& sub) {
    using F = std::decay_t<decltype(sub)>;
    if constexpr (std::is_same_v<F, std::decay_t<decltype(m.slots())>>) {
      flatten(name, sub[i], leaf);
    } else if (std::string_view(field) != "count") {
      name = field;
      flatten(name, sub, leaf);
      name.clear();
    }
  };
  fields(m, v);
}

template <typename T>
std::vector<std::string> columns_of() {
  if constexpr (std::is_same_v<T, msg::SampleBlock>) {
    return kSampleColumns;
  } else if constexpr (std::is_same_v<T, msg::ControllerParams>) {
    std::vector<std::string> cols{"log_time_ns", "publish_time_ns"};
    auto leaf = [&cols](const std::string& n, const auto&) { cols.push_back(n); };
    slot_row(msg::ControllerParams{}, 0, leaf);
    return cols;
  } else {
    std::vector<std::string> cols{"log_time_ns", "publish_time_ns"};
    std::string name;
    auto leaf = [&cols](const std::string& n, const auto&) { cols.push_back(n); };
    const T prototype{};  // arrays have fixed sizes: the columns do not depend on the value
    flatten(name, prototype, leaf);
    return cols;
  }
}

template <typename T>
T decode_or_throw(const std::uint8_t* data, std::size_t size) {
  T m;
  if (!decode(data, size, m)) {
    throw std::runtime_error("cannot decode " + idl_type_name<T>() + " from " + std::to_string(size) + " bytes");
  }
  return m;
}

template <typename T>
nlohmann::json json_of(const std::uint8_t* data, std::size_t size) {
  return to_json(decode_or_throw<T>(data, size));
}

template <typename T>
void rows_of(const std::uint8_t* data, std::size_t size, std::uint64_t log_ns, std::uint64_t pub_ns, std::ostream& out) {
  const T m = decode_or_throw<T>(data, size);
  std::string s;
  const auto start_row = [&] {
    put_uint(s, log_ns);
    s += ',';
    put_uint(s, pub_ns);
  };
  if constexpr (std::is_same_v<T, msg::SampleBlock>) {
    const std::size_t n = std::min<std::size_t>(m.count(), m.r().size());
    s.reserve(n * 128);
    for (std::size_t i = 0; i < n; ++i) {
      start_row();
      for (const std::uint64_t x : {m.run_id(), m.block_seq(), std::uint64_t{m.first_k() + i}}) {
        s += ',';
        put_uint(s, x);
      }
      for (const double x : {m.r()[i], m.y_m()[i], m.y()[i], m.u()[i]}) {
        s += ',';
        put_double(s, x);
      }
      s += ',';
      put_uint(s, m.flags()[i]);
      s += ',';
      put_uint(s, m.theta_sequence());
      s += '\n';
    }
  } else if constexpr (std::is_same_v<T, msg::ControllerParams>) {
    auto leaf = [&s](const std::string&, const auto& x) {
      s += ',';
      put_cell(s, x);
    };
    for (std::size_t i = 0; i < std::min<std::size_t>(m.count(), m.slots().size()); ++i) {
      start_row();
      slot_row(m, i, leaf);
      s += '\n';
    }
  } else {
    start_row();
    std::string name;
    auto leaf = [&s](const std::string&, const auto& x) {
      s += ',';
      put_cell(s, x);
    };
    flatten(name, m, leaf);
    s += '\n';
  }
  out << s;
}

// ---- the registry of type names ----
struct TypeOps {
  std::uint32_t max_size;
  nlohmann::json (*json)(const std::uint8_t*, std::size_t);
  std::vector<std::string> (*columns)();
  void (*rows)(const std::uint8_t*, std::size_t, std::uint64_t, std::uint64_t, std::ostream&);
};

template <typename T>
TypeOps ops_of() {
  return {pubsub<T>().m_typeSize, &json_of<T>, &columns_of<T>, &rows_of<T>};
}

const std::map<std::string, TypeOps, std::less<>>& registry() {
  static const std::map<std::string, TypeOps, std::less<>> r{
#define NANOMRAC_ENTRY(T) {idl_type_name<msg::T>(), ops_of<msg::T>()},
      NANOMRAC_IDL_STRUCTS(NANOMRAC_ENTRY)
#undef NANOMRAC_ENTRY
  };
  return r;
}

std::string join(const std::vector<std::string>& v) {
  std::string s;
  for (const auto& x : v) s += (s.empty() ? "" : ", ") + x;
  return s;
}

const TypeOps& ops(const std::string& type_name) {
  const auto& r = registry();
  const auto it = r.find(type_name);
  if (it == r.end()) throw std::invalid_argument("unknown DDS type '" + type_name + "' (known: " + join(type_names()) + ")");
  return it->second;
}

}  // namespace

// ---- public ----

template <typename T>
const std::string& idl_type_name() {
  static const std::string name = pubsub<T>().getName();
  return name;
}

template <typename T>
std::vector<std::uint8_t> encode(const T& v) {
  auto& ps = pubsub<T>();
  void* p = const_cast<T*>(&v);  // the generated serialize only reads it
  eprosima::fastrtps::rtps::SerializedPayload_t payload(ps.getSerializedSizeProvider(p)());
  if (!ps.serialize(p, &payload)) throw std::runtime_error("cannot encode " + idl_type_name<T>());
  return {payload.data, payload.data + payload.length};
}

template <typename T>
bool decode(const std::uint8_t* data, std::size_t size, T& out) {
  if (size > std::numeric_limits<std::uint32_t>::max()) return false;
  eprosima::fastrtps::rtps::SerializedPayload_t payload(static_cast<std::uint32_t>(std::max<std::size_t>(size, 4)));
  if (size != 0) std::memcpy(payload.data, data, size);
  payload.length = static_cast<std::uint32_t>(size);
  try {
    return pubsub<T>().deserialize(&payload, &out);
  } catch (const eprosima::fastcdr::exception::Exception&) {  // e.g. an unknown encapsulation
    return false;
  }
}

#define NANOMRAC_PUBLIC(T)                                                                   \
  template const std::string& idl_type_name<msg::T>();                                     \
  template std::vector<std::uint8_t> encode<msg::T>(const msg::T&);                         \
  template bool decode<msg::T>(const std::uint8_t*, std::size_t, msg::T&);                  \
  nlohmann::json to_json(const msg::T& m) { return object_of(m); }
NANOMRAC_IDL_STRUCTS(NANOMRAC_PUBLIC)
#undef NANOMRAC_PUBLIC

const std::vector<std::pair<std::string, std::string>>& topic_types() {
  // Each topic of the registry (common/dds/topics.def) with its IDL type's name.
  static const std::vector<std::pair<std::string, std::string>> table{
#define NANOMRAC_IDENTITY(...)
#define NANOMRAC_TOPIC(id, short_name, type, ...) {topics::id.name, idl_type_name<msg::type>()},
#include "dds/topics.def"
#undef NANOMRAC_TOPIC
#undef NANOMRAC_IDENTITY
  };
  return table;
}

std::string type_of_topic(const std::string& topic) {
  std::vector<std::string> known;
  for (const auto& [name, type] : topic_types()) {
    if (name == topic) return type;
    known.push_back(name);
  }
  throw std::invalid_argument("unknown topic '" + topic + "' (known: " + join(known) + ")");
}

const std::vector<std::string>& type_names() {
  static const std::vector<std::string> names{
#define NANOMRAC_NAME(T) idl_type_name<msg::T>(),
      NANOMRAC_IDL_STRUCTS(NANOMRAC_NAME)
#undef NANOMRAC_NAME
  };
  return names;
}

std::uint32_t max_wire_size(const std::string& type_name) { return ops(type_name).max_size; }

nlohmann::json decode_json(const std::string& type_name, const std::uint8_t* data, std::size_t size) {
  return ops(type_name).json(data, size);
}

std::vector<std::string> csv_columns(const std::string& type_name) { return ops(type_name).columns(); }

void csv_rows(const std::string& type_name, const std::uint8_t* data, std::size_t size, std::uint64_t log_time_ns,
              std::uint64_t publish_time_ns, std::ostream& out) {
  ops(type_name).rows(data, size, log_time_ns, publish_time_ns, out);
}

}  // namespace nanomrac::dds
