#pragma once
// The wire bytes of every DDS type of idl/nanomrac.idl, decoded into JSON and CSV (for
// `mrac record export FILE --topic T --json|--csv`: recordings hold each message's raw
// serialised payload, i.e. the 4-byte encapsulation header + CDR, exactly what the
// writer's generated PubSubType made), and the inverse (encode) for tests and tools.
//
// One table in json.cpp lists every struct of the IDL once (type -> generated
// PubSubType; the type name is the PubSubType's own); each struct's fields are listed
// once, in IDL order, and give both its JSON object and (flattened) its CSV columns.
// Decoding goes through the generated PubSubType::deserialize, so it reads both byte
// orders (the encapsulation says which). Fast DDS headers stay in json.cpp: the
// templates below are explicitly instantiated there for every struct of the IDL
// (another T does not link).
//
// JSON (to_json, decode_json): one object per struct, keys exactly the IDL field names;
// nested structs as nested objects; arrays as JSON arrays (all elements: SampleBlock's
// r, y_m, y, u, flags have 200, of which `count` are valid); enums as their IDL names
// ("STATE_ACTIVE", "CMD_START_RUN", "FAULT_NONE"; a value outside the IDL's enumerators,
// which only corrupt bytes give, as its number); unsigned long / unsigned long long as
// JSON unsigned integers; booleans as true/false; doubles as numbers (the json keeps
// NaN and +-Inf as doubles, which dump() writes as null); strings as strings, any byte
// sequence that is not valid UTF-8 (e.g. a multi-byte character cut by the bound of a
// string<N>) replaced by U+FFFD, so that dump() never throws.
//
// CSV (csv_columns, csv_rows): every row starts with log_time_ns,publish_time_ns (the
// caller's, e.g. the recording's log and publish times).
//  - SampleBlock: one row per valid sample i < count (count clamped to the 200 elements):
//    log_time_ns,publish_time_ns,run_id,block_seq,k,r,y_m,y,u,flags,theta_sequence with
//    k = first_k + i.
//  - ControllerParams: one row per valid slot i < count (clamped to kThetaSlots):
//    log_time_ns,publish_time_ns,run_id, the slot's fields (sequence_number, valid_from, k,
//    theta1[0] ... a0, normalised_error), then refusals,gaps,adapting,publish_ns.
//  - every other type: one row per message; the columns are its JSON object flattened in
//    IDL field order, nested struct fields as dotted names (config.design.fc_hz), array
//    elements as name[i] (theta1[0] ... theta1[5]).
//  Values: integers in decimal; booleans true/false; enums their IDL names (as in JSON);
//  doubles in the shortest form that reads back to the same double (std::to_chars, e.g.
//  5e+07, 0.1), NaN as nan, infinities as inf / -inf; strings as they are (invalid UTF-8
//  replaced as in JSON), quoted per RFC 4180 ("..." with "" for a quote) when they
//  contain a comma, a quote, CR or LF. Rows end with "\n"; csv_rows writes no header.
//
// Thread safety: every function may be called from several threads at once.

#include <cstddef>
#include <cstdint>
#include <iosfwd>
#include <string>
#include <utility>
#include <vector>

#include <nlohmann/json.hpp>

#include "idl/nanomrac.h"
#include "idl/nanomrac_fields.h"

namespace nanomrac::dds {

// ---- topics and type names ----

/// The IDL type name of each recorded topic, e.g. ("nanomrac/samples",
/// "nanomrac::msg::SampleBlock"): every topic of dds/topics.hpp, in its order.
const std::vector<std::pair<std::string, std::string>>& topic_types();

/// The IDL type name of a topic of topic_types(). Throws std::invalid_argument naming the
/// topic and listing the known ones if it is not one of them.
std::string type_of_topic(const std::string& topic);

/// Every struct of the IDL ("nanomrac::msg::SampleBlock", ...), in IDL order: the type
/// names decode_json, csv_columns and csv_rows accept (nested ones such as
/// "nanomrac::msg::DesignSettings" included: they have PubSubTypes too).
const std::vector<std::string>& type_names();

/// The IDL type name of a generated type T ("nanomrac::msg::RunInfo" for msg::RunInfo),
/// as its PubSubType registers it with Fast DDS.
template <typename T>
const std::string& idl_type_name();

/// The largest serialised payload of a type (its generated PubSubType's m_typeSize,
/// encapsulation included). Throws std::invalid_argument for an unknown type name.
std::uint32_t max_wire_size(const std::string& type_name);

// ---- bytes ----

/// Serialises a value with its generated PubSubType into wire bytes (encapsulation +
/// CDR, the host's byte order): what a DataWriter sends and a recording holds. A string
/// longer than its IDL bound cannot occur (the generated fixed_string<N> truncates).
template <typename T>
std::vector<std::uint8_t> encode(const T& v);

/// Deserialises wire bytes (encapsulation + CDR, either byte order) with the generated
/// PubSubType into `out`. False when they do not deserialise (too short, e.g. truncated;
/// an unknown encapsulation); `out` is then unspecified. Trailing bytes are ignored.
template <typename T>
bool decode(const std::uint8_t* data, std::size_t size, T& out);

/// decode() of the named IDL type ("nanomrac::msg::X", one of type_names()), then
/// to_json(). Throws std::invalid_argument naming the type if it is unknown, and
/// std::runtime_error("cannot decode <type> from N bytes") when the bytes do not
/// deserialise.
nlohmann::json decode_json(const std::string& type_name, const std::uint8_t* data, std::size_t size);

// ---- JSON: one object per struct (see the top of this file) ----
//
// Note: dds/convert.hpp declares std::string to_json(const msg::RunSummary&, int indent = 2)
// in this namespace too; with both headers included, a one-argument call on a RunSummary
// is ambiguous (name the overload, or pass the indent for the string one).

// to_json(const msg::T&) for every struct T of the IDL (the list generated from it).
#define NANOMRAC_TO_JSON_DECL(T) nlohmann::json to_json(const msg::T& m);
NANOMRAC_IDL_STRUCTS(NANOMRAC_TO_JSON_DECL)
#undef NANOMRAC_TO_JSON_DECL

// ---- CSV (see the top of this file) ----

/// The CSV column names of a type (log_time_ns,publish_time_ns first). Throws
/// std::invalid_argument for an unknown type name, as decode_json.
std::vector<std::string> csv_columns(const std::string& type_name);

/// Decodes one message and writes its CSV rows (SampleBlock: one per valid sample;
/// ControllerParams: one per valid slot; other types: one) to `out`, matching csv_columns(type_name). Throws like decode_json;
/// nothing is written when it throws.
void csv_rows(const std::string& type_name, const std::uint8_t* data, std::size_t size, std::uint64_t log_time_ns,
              std::uint64_t publish_time_ns, std::ostream& out);

}  // namespace nanomrac::dds
