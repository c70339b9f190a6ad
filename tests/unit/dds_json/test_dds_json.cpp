// dds/json.hpp: the wire bytes of every IDL type as JSON and CSV. Values go through the
// generated PubSubTypes (encode) and come back through decode_json / csv_rows; the field
// names, array lengths, CSV columns, enumerator names and topics are checked against
// idl/nanomrac.idl and dds/topics.hpp themselves, so a field or topic added there and not
// here fails a test.
#include <algorithm>
#include <cmath>
#include <cstdlib>
#include <cstring>
#include <fstream>
#include <limits>
#include <map>
#include <random>
#include <regex>
#include <set>
#include <sstream>
#include <string>
#include <tuple>
#include <type_traits>
#include <vector>

#include <fastcdr/Cdr.h>
#include <fastcdr/FastBuffer.h>
#include <gtest/gtest.h>

#include "dds/json.hpp"
#include "dds/topics.hpp"

namespace nd = nanomrac::dds;
namespace msg = nanomrac::msg;
using nlohmann::json;

namespace {

using AllTypes = std::tuple<msg::SampleBlock, msg::ThetaSlot, msg::ControllerParams, msg::LoopStatus, msg::NodeStatus,
                            msg::DaqCommand, msg::DaqSample, msg::PlantTruth, msg::DesignSettings,
                            msg::EstimatorSettings, msg::TwinSettings, msg::GuardSettings, msg::LoopSettings, msg::StageAxisSettings, msg::CouplingSettings, msg::SurfaceSettings,
                            msg::StageSettings, msg::Configuration, msg::PlantParameters,
                            msg::RunSpec, msg::Waveform, msg::RunInfo, msg::RunNotes, msg::RunSummary, msg::ScanLine, msg::ScanEvent, msg::Command, msg::CommandReply,
                            msg::AuditEntry, msg::RecorderStatus>;

std::string read_text(const std::string& path) {
  std::ifstream in(path);
  EXPECT_TRUE(in.good()) << path;
  std::stringstream ss;
  ss << in.rdbuf();
  return ss.str();
}

std::string trim(const std::string& s) {
  const auto b = s.find_first_not_of(" \t\r\n");
  if (b == std::string::npos) return "";
  return s.substr(b, s.find_last_not_of(" \t\r\n") - b + 1);
}

// ---- a minimal reader of idl/nanomrac.idl: structs (fields in order) and enums ----
struct IdlField {
  std::string type;
  std::string name;
  std::size_t array = 0;  // 0: not an array
};
struct Idl {
  std::vector<std::string> struct_order;
  std::map<std::string, std::vector<IdlField>> structs;
  std::map<std::string, std::vector<std::string>> enums;
};

const Idl& idl() {
  static const Idl parsed = [] {
    Idl r;
    const std::string text =
        std::regex_replace(read_text(NANOMRAC_SOURCE_DIR "/idl/nanomrac.idl"), std::regex("//[^\n]*"), "");
    const std::regex st(R"(struct\s+(\w+)\s*\{([^}]*)\})"), en(R"(enum\s+(\w+)\s*\{([^}]*)\})");
    const std::regex decl(R"(^(.*\S)\s+(\w+)\s*(?:\[\s*(\d+)\s*\])?$)");
    for (std::sregex_iterator it(text.begin(), text.end(), st), end; it != end; ++it) {
      const std::string name = (*it)[1];
      r.struct_order.push_back(name);
      std::stringstream body((*it)[2].str());
      for (std::string d; std::getline(body, d, ';');) {
        d = trim(std::regex_replace(d, std::regex(R"(\s+)"), " "));
        if (d.empty()) continue;
        std::smatch m;
        EXPECT_TRUE(std::regex_match(d, m, decl)) << d;
        r.structs[name].push_back({m[1], m[2], m[3].matched ? std::stoul(m[3]) : 0});
      }
    }
    for (std::sregex_iterator it(text.begin(), text.end(), en), end; it != end; ++it) {
      std::stringstream body((*it)[2].str());
      for (std::string e; std::getline(body, e, ',');) {
        if (!trim(e).empty()) r.enums[(*it)[1]].push_back(trim(e));
      }
    }
    return r;
  }();
  return parsed;
}

/// The CSV columns of an IDL struct, flattened from the IDL (without the two time columns).
void idl_columns(const std::string& type, const std::string& prefix, std::vector<std::string>& out) {
  for (const auto& f : idl().structs.at(type)) {
    const std::string n = prefix.empty() ? f.name : prefix + "." + f.name;
    const auto emit = [&](const std::string& name) {
      if (idl().structs.count(f.type) != 0) {
        idl_columns(f.type, name, out);
      } else {
        out.push_back(name);
      }
    };
    if (f.array == 0) {
      emit(n);
    } else {
      for (std::size_t i = 0; i < f.array; ++i) emit(n + "[" + std::to_string(i) + "]");
    }
  }
}

/// j has exactly the IDL fields of `type`, each of the JSON kind its IDL type gives.
void expect_shape(const std::string& type, const json& j, const std::string& path) {
  ASSERT_TRUE(j.is_object()) << path;
  std::set<std::string> keys, want;
  for (const auto& [k, v] : j.items()) keys.insert(k);
  for (const auto& f : idl().structs.at(type)) want.insert(f.name);
  EXPECT_EQ(keys, want) << path;
  for (const auto& f : idl().structs.at(type)) {
    if (!j.contains(f.name)) continue;
    const std::string p = path + "." + f.name;
    const auto check = [&](const json& x) {
      if (idl().structs.count(f.type) != 0) {
        expect_shape(f.type, x, p);
      } else if (idl().enums.count(f.type) != 0 || f.type.rfind("string", 0) == 0) {
        EXPECT_TRUE(x.is_string()) << p;
      } else if (f.type == "double") {
        EXPECT_TRUE(x.is_number_float()) << p;
      } else if (f.type == "boolean") {
        EXPECT_TRUE(x.is_boolean()) << p;
      } else {
        EXPECT_TRUE(f.type == "unsigned long" || f.type == "unsigned long long") << p << ": " << f.type;
        EXPECT_TRUE(x.is_number_unsigned()) << p;
      }
    };
    if (f.array == 0) {
      check(j[f.name]);
    } else {
      ASSERT_TRUE(j[f.name].is_array()) << p;
      EXPECT_EQ(j[f.name].size(), f.array) << p;
      for (const auto& e : j[f.name]) check(e);
    }
  }
}

template <typename T>
json wire_json(const T& v) {
  const auto bytes = nd::encode(v);
  return nd::decode_json(nd::idl_type_name<T>(), bytes.data(), bytes.size());
}

/// The JSON of a default T, directly and through the wire, has the shape the IDL gives.
template <typename T>
void expect_json_shape(const T& v) {
  const std::string name = nd::idl_type_name<T>().substr(std::string("nanomrac::msg::").size());
  expect_shape(name, nd::to_json(v), name);
  expect_shape(name, wire_json(v), name);
}

/// RFC 4180 lines into cells (quoted cells may hold , " CR LF).
std::vector<std::vector<std::string>> parse_csv(const std::string& s) {
  std::vector<std::vector<std::string>> rows;
  std::vector<std::string> row;
  std::string cell;
  bool quoted = false;
  for (std::size_t i = 0; i < s.size(); ++i) {
    const char c = s[i];
    if (quoted) {
      if (c == '"' && i + 1 < s.size() && s[i + 1] == '"') {
        cell += '"';
        ++i;
      } else if (c == '"') {
        quoted = false;
      } else {
        cell += c;
      }
    } else if (c == '"') {
      quoted = true;
    } else if (c == ',') {
      row.push_back(cell);
      cell.clear();
    } else if (c == '\n') {
      row.push_back(cell);
      cell.clear();
      rows.push_back(row);
      row.clear();
    } else {
      cell += c;
    }
  }
  EXPECT_TRUE(cell.empty() && row.empty()) << "the last row does not end with a newline";
  return rows;
}

/// One message as CSV: column name -> cell (exactly one row, as many cells as columns).
template <typename T>
std::map<std::string, std::string> csv_record(const T& v, std::uint64_t log_ns = 11, std::uint64_t pub_ns = 22) {
  const auto bytes = nd::encode(v);
  std::ostringstream out;
  nd::csv_rows(nd::idl_type_name<T>(), bytes.data(), bytes.size(), log_ns, pub_ns, out);
  const auto cols = nd::csv_columns(nd::idl_type_name<T>());
  const auto rows = parse_csv(out.str());
  std::map<std::string, std::string> rec;
  EXPECT_EQ(rows.size(), 1u);
  if (rows.size() != 1) return rec;
  EXPECT_EQ(rows[0].size(), cols.size());
  for (std::size_t i = 0; i < cols.size() && i < rows[0].size(); ++i) rec[cols[i]] = rows[0][i];
  return rec;
}

bool same_bits(double a, double b) { return std::memcmp(&a, &b, sizeof a) == 0; }

double parse_double(const std::string& s) {
  char* end = nullptr;
  const double d = std::strtod(s.c_str(), &end);
  EXPECT_EQ(*end, '\0') << s;
  return d;
}

msg::Configuration distinctive_config() {
  msg::Configuration c;
  c.config_id(41);
  c.design().fc(1050.5);
  c.design().fm(880.25);
  c.design().fl(910.125);
  c.design().fs(40000);
  auto& e = c.estimator();
  e.law(msg::LAW_LEAST_SQUARES);
  e.prefilter(msg::PREFILTER_NONE);
  e.map_every(20);
  e.theta_delay(600);
  e.kappa(3.5);
  e.alpha0(0.01);
  e.gamma() = {4e6, 40.5, 5e7};
  e.projection(true);
  e.dead_zone(0.02);
  e.k2(1e-9);
  e.w1_lo_hz(10);
  e.w1_hi_hz(2000);
  c.twin().mode(nanomrac::msg::TWIN_MODE_IDEAL);
  c.twin().seed(0xFFFFFFFFFFFFFFF0ull);
  auto& l = c.loop();
  l.clock(msg::CLOCK_MODE_LOCKSTEP);
  l.daq(msg::DAQ_TWIN);
  l.daq_timeout_ms(250);
  l.estimator_timeout_ms(750);
  l.status_period_ms(100);
  l.safe_u(-0.5);
  l.anti_windup(true);
  l.harmonics(3);
  l.harmonic_rate(0.125);
  l.harmonic_first(2);
  l.guard().max_error_um(7.5);
  l.guard().max_error_ms(12);
  l.guard().max_position_um(80);
  l.guard().max_saturation_ms(30);
  return c;
}

msg::RunSpec distinctive_spec() {
  msg::RunSpec s;
  s.preset() = "payload-step";
  s.reference(msg::REFERENCE_SINE);
  s.amplitude_um(12.5);
  s.fr_hz(25);
  s.duration_s(0.3);
  s.payload_at_start(true);
  s.change_time_s(std::numeric_limits<double>::infinity());
  s.adapt(false);
  s.initial_estimate_scale(0.8);
  s.initial_estimate().b0(2.1e6);
  s.initial_estimate().a1(120);
  s.initial_estimate().a0(20e6);
  s.clock(msg::CLOCK_MODE_FREERUN);
  return s;
}

}  // namespace

// ---- topics and type names ----

TEST(DdsJson, TypeOfTopic) {
  EXPECT_EQ(nd::type_of_topic("nanomrac/samples"), "nanomrac::msg::SampleBlock");
  EXPECT_EQ(nd::type_of_topic(nd::topics::kThetaC.name), "nanomrac::msg::ControllerParams");
  EXPECT_EQ(nd::type_of_topic(nd::topics::kRun.name), "nanomrac::msg::RunInfo");
  EXPECT_EQ(nd::type_of_topic(nd::topics::kConfig.name), "nanomrac::msg::Configuration");
  EXPECT_EQ(nd::type_of_topic(nd::topics::kCommandReply.name), "nanomrac::msg::CommandReply");
  EXPECT_EQ(nd::type_of_topic(nd::topics::kAudit.name), "nanomrac::msg::AuditEntry");
  try {
    nd::type_of_topic("nanomrac/nope");
    FAIL() << "no throw";
  } catch (const std::invalid_argument& e) {
    EXPECT_NE(std::string(e.what()).find("nanomrac/nope"), std::string::npos) << e.what();
    EXPECT_NE(std::string(e.what()).find("nanomrac/samples"), std::string::npos) << e.what();
  }
}

TEST(DdsJson, TopicTypesCoverEveryTopicOfTheRegistryInOrder) {
  // The registry's text (common/dds/topics.def), read independently of the macros.
  const std::string text = read_text(NANOMRAC_SOURCE_DIR "/common/dds/topics.def");
  const std::regex re(R"re(\nNANOMRAC_TOPIC\(\w+, "([^"]+)", (\w+),)re");
  std::vector<std::string> want, got, want_types;
  for (std::sregex_iterator it(text.begin(), text.end(), re), end; it != end; ++it) {
    want.push_back("nanomrac/" + std::string((*it)[1]));
    want_types.push_back((*it)[2]);
  }
  for (const auto& [topic, type] : nd::topic_types()) {
    got.push_back(topic);
    EXPECT_NE(std::find(nd::type_names().begin(), nd::type_names().end(), type), nd::type_names().end()) << type;
    EXPECT_EQ(nd::type_of_topic(topic), type);
  }
  EXPECT_GE(want.size(), 14u);
  ASSERT_EQ(got, want);
  for (std::size_t i = 0; i < want.size(); ++i) {
    const std::string type = nd::topic_types()[i].second;
    EXPECT_EQ(type.substr(type.rfind(':') + 1), want_types[i]) << want[i];
  }
}

TEST(DdsJson, TypeNamesAreEveryStructOfTheIdlInOrder) {
  std::vector<std::string> want;
  for (const auto& s : idl().struct_order) want.push_back("nanomrac::msg::" + s);
  EXPECT_EQ(nd::type_names(), want);
  std::vector<std::string> listed;
  std::apply([&](auto... v) { (listed.push_back(nd::idl_type_name<decltype(v)>()), ...); }, AllTypes{});
  EXPECT_EQ(listed, want);
  EXPECT_EQ(nd::max_wire_size("nanomrac::msg::DaqSample"), 4u + 8 + 8 + 8 + 2 * 8 + 8);  // + a scan's y, z and height
  EXPECT_GT(nd::max_wire_size("nanomrac::msg::SampleBlock"), 200u * 36);
}

// ---- JSON and CSV shapes against the IDL ----

TEST(DdsJson, JsonHasExactlyTheIdlFieldsOfEveryType) {
  std::apply([](const auto&... v) { (expect_json_shape(v), ...); }, AllTypes{});
}

TEST(DdsJson, CsvColumnsAreTheIdlFieldsFlattened) {
  for (const auto& s : idl().struct_order) {
    if (s == "SampleBlock") continue;
    std::vector<std::string> want{"log_time_ns", "publish_time_ns"};
    idl_columns(s, "", want);
    if (s == "ControllerParams") {
      // One row per slot: slot 0's columns unprefixed in place of the slots, no count.
      std::vector<std::string> per_slot;
      for (const auto& c : want)
        if (c.rfind("slots[0].", 0) == 0) per_slot.push_back(c.substr(9));
        else if (c != "count" && c.rfind("slots[", 0) != 0) per_slot.push_back(c);
      want = per_slot;
    }
    EXPECT_EQ(nd::csv_columns("nanomrac::msg::" + s), want) << s;
  }
  const auto cfg = nd::csv_columns("nanomrac::msg::Configuration");
  for (const char* c : {"config_id", "design.fc", "estimator.gamma[2]", "twin.seed", "loop.guard.max_saturation_ms"}) {
    EXPECT_NE(std::find(cfg.begin(), cfg.end(), c), cfg.end()) << c;
  }
  const auto run = nd::csv_columns("nanomrac::msg::RunInfo");
  for (const char* c : {"run_id", "config.estimator.gamma[2]", "config.design.fc", "spec.initial_estimate.a0", "clock"}) {
    EXPECT_NE(std::find(run.begin(), run.end(), c), run.end()) << c;
  }
  EXPECT_EQ(nd::csv_columns("nanomrac::msg::SampleBlock"),
            (std::vector<std::string>{"log_time_ns", "publish_time_ns", "run_id", "block_seq", "k", "r", "y_m", "y", "u",
                                      "flags", "theta_sequence"}));
}

TEST(DdsJson, EveryEnumeratorHasItsIdlName) {
  const auto& e = idl().enums;
  ASSERT_EQ(e.count("NodeState") + e.count("FaultCode") + e.count("CommandKind"), 3u);
  for (std::size_t i = 0; i < e.at("NodeState").size(); ++i) {
    msg::LoopStatus s;
    s.state(static_cast<msg::NodeState>(i));
    EXPECT_EQ(wire_json(s)["state"], e.at("NodeState")[i]);
    EXPECT_EQ(csv_record(s)["state"], e.at("NodeState")[i]);
  }
  for (std::size_t i = 0; i < e.at("FaultCode").size(); ++i) {
    msg::LoopStatus s;
    s.fault(static_cast<msg::FaultCode>(i));
    EXPECT_EQ(wire_json(s)["fault"], e.at("FaultCode")[i]);
  }
  for (std::size_t i = 0; i < e.at("CommandKind").size(); ++i) {
    msg::Command c;
    c.kind(static_cast<msg::CommandKind>(i));
    EXPECT_EQ(wire_json(c)["kind"], e.at("CommandKind")[i]);
  }
  // A value outside the IDL (only corrupt bytes give one): its number.
  msg::CommandReply r;
  r.state(static_cast<msg::NodeState>(77));
  EXPECT_EQ(wire_json(r)["state"], 77);
  EXPECT_EQ(csv_record(r)["state"], "77");
}

// ---- every topic type: distinctive values through the wire ----

TEST(DdsJson, SampleBlockJson) {
  msg::SampleBlock b;
  b.run_id(7);
  b.block_seq(0xFFFFFFFFFFFFFFFFull);
  b.first_k(123456789012ull);
  b.count(2);
  b.theta_sequence(99);
  b.r()[0] = 1.25;
  b.y_m()[1] = -3.5;
  b.y()[199] = 1e-300;
  b.u()[0] = 9.75;
  b.flags()[1] = 3;
  const auto bytes = nd::encode(b);
  const json j = nd::decode_json("nanomrac::msg::SampleBlock", bytes.data(), bytes.size());
  EXPECT_EQ(j["run_id"], 7u);
  EXPECT_EQ(j["block_seq"].get<std::uint64_t>(), 0xFFFFFFFFFFFFFFFFull);
  EXPECT_TRUE(j["block_seq"].is_number_unsigned());
  EXPECT_EQ(j["first_k"], 123456789012ull);
  EXPECT_EQ(j["count"], 2u);
  EXPECT_EQ(j["theta_sequence"], 99u);
  EXPECT_EQ(j["r"].size(), 200u);
  EXPECT_EQ(j["r"][0], 1.25);
  EXPECT_EQ(j["y_m"][1], -3.5);
  EXPECT_EQ(j["y"][199], 1e-300);
  EXPECT_EQ(j["u"][0], 9.75);
  EXPECT_EQ(j["flags"][1], 3u);
  EXPECT_EQ(json::parse(j.dump())["block_seq"].get<std::uint64_t>(), 0xFFFFFFFFFFFFFFFFull);
}

TEST(DdsJson, ControllerParamsJson) {
  msg::ControllerParams p;
  p.run_id(3);
  p.count(2);
  msg::ThetaSlot& s = p.slots()[1];
  s.sequence_number(17);
  s.valid_from(4000);
  s.k(679);
  s.theta1() = {1, 2, 3, 4, 5, 6.5};
  s.theta2() = {-1, -2, -3, -4, -5, -6.5};
  s.theta3(0.75);
  s.c0(1.5);
  s.b0(2.1e6);
  s.a1(120);
  s.a0(2e7);
  s.normalised_error(0.003);
  p.refusals(2);
  p.gaps(1);
  p.adapting(true);
  p.publish_ns(1234567890123ull);
  const json j = wire_json(p);
  EXPECT_EQ(j["count"], 2u);
  ASSERT_EQ(j["slots"].size(), msg::kThetaSlots);
  const json& x = j["slots"][1];
  EXPECT_EQ(x["sequence_number"], 17u);
  EXPECT_EQ(x["valid_from"], 4000u);
  EXPECT_EQ(x["k"], 679u);
  EXPECT_EQ(x["theta1"][5], 6.5);
  EXPECT_EQ(x["theta2"][0], -1.0);
  EXPECT_EQ(x["theta3"], 0.75);
  EXPECT_EQ(x["c0"], 1.5);
  EXPECT_EQ(x["b0"], 2.1e6);
  EXPECT_EQ(x["a0"], 2e7);
  EXPECT_EQ(x["normalised_error"], 0.003);
  EXPECT_EQ(j["refusals"], 2u);
  EXPECT_EQ(j["gaps"], 1u);
  EXPECT_EQ(j["adapting"], true);
  EXPECT_EQ(j["publish_ns"], 1234567890123ull);
  // CSV: one row per valid slot (count), the slot's fields unprefixed, the message's around.
  p.slots()[2].k(99);  // past count: not exported
  const auto bytes = nd::encode(p);
  std::ostringstream out;
  nd::csv_rows("nanomrac::msg::ControllerParams", bytes.data(), bytes.size(), 11, 22, out);
  const auto rows = parse_csv(out.str());
  const auto cols = nd::csv_columns("nanomrac::msg::ControllerParams");
  ASSERT_EQ(rows.size(), 2u);
  ASSERT_EQ(cols.size(), 2u + 1u + (3u + 6u + 6u + 6u) + 5u);  // ... refusals, gaps, adapting, publish_ns, axis
  ASSERT_EQ(rows[0].size(), cols.size());
  ASSERT_EQ(rows[1].size(), cols.size());
  std::map<std::string, std::string> row1;
  for (std::size_t i = 0; i < cols.size(); ++i) row1[cols[i]] = rows[1][i];
  EXPECT_EQ(cols[2], "run_id");
  EXPECT_EQ(cols[3], "sequence_number");
  EXPECT_EQ(cols.back(), "axis");
  EXPECT_EQ(row1.at("log_time_ns"), "11");
  EXPECT_EQ(row1.at("run_id"), "3");
  EXPECT_EQ(row1.at("k"), "679");
  EXPECT_EQ(row1.at("theta1[5]"), "6.5");
  EXPECT_EQ(row1.at("theta2[0]"), "-1");
  EXPECT_EQ(row1.at("normalised_error"), "0.003");
  EXPECT_EQ(row1.at("adapting"), "true");
  EXPECT_EQ(rows[0][cols.size() - 5], "2");  // refusals, on every row
  EXPECT_EQ(rows[0][5], "0");                // slot 0's k
}

TEST(DdsJson, LoopStatusJsonAndNonFiniteDoubles) {
  msg::LoopStatus s;
  s.run_id(9);
  s.state(msg::STATE_FAULT);
  s.fault(msg::FAULT_GUARD);
  s.reason() = "guard: |e| > 7.5 um for 12 ms";
  s.config_id(4);
  s.k(123);
  s.overruns(1);
  s.late_hist() = {10, 20, 30, 40, 50, 60, 70, 80};
  s.compute_p50_us(1.5);
  s.compute_p99_us(std::numeric_limits<double>::infinity());
  s.compute_max_us(-std::numeric_limits<double>::infinity());
  s.saturations(6);
  s.theta_sequence(8);
  s.theta_refusals(2);
  s.ring_drops(3);
  s.blocks_published(1000);
  s.estimator_alive(true);
  s.rmse_um(std::numeric_limits<double>::quiet_NaN());
  s.max_err_um(0.1);
  const json j = wire_json(s);
  EXPECT_EQ(j["state"], "STATE_FAULT");
  EXPECT_EQ(j["fault"], "FAULT_GUARD");
  EXPECT_EQ(j["reason"], "guard: |e| > 7.5 um for 12 ms");
  EXPECT_EQ(j["late_hist"][7], 80u);
  EXPECT_EQ(j["blocks_published"], 1000u);
  EXPECT_EQ(j["estimator_alive"], true);
  EXPECT_EQ(j["max_err_um"], 0.1);
  // Non-finite doubles: null in the JSON text, nan / inf / -inf in the CSV.
  const json back = json::parse(j.dump());
  EXPECT_TRUE(back["rmse_um"].is_null());
  EXPECT_TRUE(back["compute_p99_us"].is_null());
  EXPECT_TRUE(back["compute_max_us"].is_null());
  EXPECT_EQ(back["compute_p50_us"], 1.5);
  const auto rec = csv_record(s);
  EXPECT_EQ(rec.at("rmse_um"), "nan");
  EXPECT_EQ(rec.at("compute_p99_us"), "inf");
  EXPECT_EQ(rec.at("compute_max_us"), "-inf");
  EXPECT_EQ(rec.at("late_hist[0]"), "10");
  EXPECT_EQ(rec.at("fault"), "FAULT_GUARD");
}

TEST(DdsJson, NodeStatusJson) {
  msg::NodeStatus n;
  n.node() = "mrac-estimator";
  n.state(msg::STATE_ACTIVE);
  n.reason() = "run 4";
  n.run_id(4);
  n.config_id(2);
  n.processed(80000);
  n.gaps(3);
  const json j = wire_json(n);
  EXPECT_EQ(j["node"], "mrac-estimator");
  EXPECT_EQ(j["state"], "STATE_ACTIVE");
  EXPECT_EQ(j["reason"], "run 4");
  EXPECT_EQ(j["processed"], 80000u);
  EXPECT_EQ(j["gaps"], 3u);
}

TEST(DdsJson, DaqCommandAndDaqSampleJson) {
  msg::DaqCommand c;
  c.run_id(2);
  c.k(77);
  c.u(-4.25);
  c.start(true);
  const json jc = wire_json(c);
  EXPECT_EQ(jc["k"], 77u);
  EXPECT_EQ(jc["u"], -4.25);
  EXPECT_EQ(jc["start"], true);
  msg::DaqSample s;
  s.run_id(2);
  s.k(78);
  s.y(33.125);
  const json js = wire_json(s);
  EXPECT_EQ(js["run_id"], 2u);
  EXPECT_EQ(js["k"], 78u);
  EXPECT_EQ(js["y"], 33.125);
  const auto rec = csv_record(s, 1000, 2000);
  EXPECT_EQ(rec.at("log_time_ns"), "1000");
  EXPECT_EQ(rec.at("publish_time_ns"), "2000");
  EXPECT_EQ(rec.at("y"), "33.125");
}

TEST(DdsJson, PlantTruthJson) {
  msg::PlantTruth t;
  t.run_id(6);
  t.k(10);
  t.position(1.5e-3);
  t.amplifier_v(42.5);
  t.payload(true);
  t.b0(2e6);
  t.a1(100);
  t.a0(3e7);
  const json j = wire_json(t);
  EXPECT_EQ(j["position"], 1.5e-3);
  EXPECT_EQ(j["amplifier_v"], 42.5);
  EXPECT_EQ(j["payload"], true);
  EXPECT_EQ(j["a0"], 3e7);
}

TEST(DdsJson, ConfigurationJson) {
  const json j = wire_json(distinctive_config());
  EXPECT_EQ(j["config_id"], 41u);
  EXPECT_EQ(j["design"]["fc"], 1050.5);
  EXPECT_EQ(j["design"]["fs"], 40000.0);
  EXPECT_EQ(j["estimator"]["law"], "LAW_LEAST_SQUARES");
  EXPECT_EQ(j["estimator"]["gamma"][2], 5e7);
  EXPECT_EQ(j["estimator"]["theta_delay"], 600u);
  EXPECT_EQ(j["estimator"]["projection"], true);
  EXPECT_EQ(j["twin"]["seed"], 0xFFFFFFFFFFFFFFF0ull);
  EXPECT_EQ(j["twin"]["mode"], "TWIN_MODE_IDEAL");
  EXPECT_EQ(j["loop"]["clock"], "CLOCK_MODE_LOCKSTEP");
  EXPECT_EQ(j["loop"]["safe_u"], -0.5);
  EXPECT_EQ(j["loop"]["guard"]["max_saturation_ms"], 30.0);
  const auto rec = csv_record(distinctive_config());
  EXPECT_EQ(rec.at("config_id"), "41");
  EXPECT_EQ(parse_double(rec.at("design.fc")), 1050.5);
  EXPECT_EQ(parse_double(rec.at("estimator.gamma[2]")), 5e7);
  EXPECT_EQ(rec.at("twin.seed"), "18446744073709551600");
  EXPECT_EQ(rec.at("loop.daq"), "DAQ_TWIN");
}

TEST(DdsJson, RunInfoJson) {
  msg::RunInfo r;
  r.run_id(12);
  r.active(true);
  r.config(distinctive_config());
  r.spec(distinctive_spec());
  r.clock(msg::CLOCK_MODE_LOCKSTEP);
  const auto bytes = nd::encode(r);
  const json j = nd::decode_json("nanomrac::msg::RunInfo", bytes.data(), bytes.size());
  EXPECT_EQ(j["run_id"], 12u);
  EXPECT_EQ(j["active"], true);
  EXPECT_EQ(j["config"]["estimator"]["gamma"][2], 5e7);
  EXPECT_EQ(j["config"]["estimator"]["gamma"][1], 40.5);
  EXPECT_EQ(j["config"]["design"]["fm"], 880.25);
  EXPECT_EQ(j["spec"]["preset"], "payload-step");
  EXPECT_EQ(j["spec"]["initial_estimate"]["a0"], 20e6);
  EXPECT_TRUE(std::isinf(j["spec"]["change_time_s"].get<double>()));
  EXPECT_EQ(j["clock"], "CLOCK_MODE_LOCKSTEP");
  const auto rec = csv_record(r);
  EXPECT_EQ(parse_double(rec.at("config.estimator.gamma[2]")), 5e7);
  EXPECT_EQ(rec.at("spec.change_time_s"), "inf");
  EXPECT_EQ(rec.at("spec.reference"), "REFERENCE_SINE");
}

TEST(DdsJson, RunSummaryJson) {
  msg::RunSummary s;
  s.run_id(8);
  s.end(msg::RUN_END_FAULT);
  s.reason() = "guard tripped";
  s.samples(12000);
  s.window() = "after 0.1 s";
  s.rmse_um(0.0123);
  s.rmse_rel(0.001);
  s.max_err_um(0.5);
  s.max_err_rel(0.04);
  s.theta_applied(30);
  s.theta_sequence(31);
  s.theta_refusals(1);
  s.estimator_losses(2);
  s.ring_drops(0);
  s.blocks_published(60);
  s.overruns(4);
  s.saturations(5);
  s.compute_p50_us(1.1);
  s.compute_p99_us(2.2);
  s.compute_max_us(9.9);
  s.theta_latency_p50_us(55);
  s.theta_latency_p99_us(120);
  s.late_hist() = {1, 2, 3, 4, 5, 6, 7, 8};
  const json j = nd::to_json(s);
  EXPECT_EQ(j, wire_json(s));
  EXPECT_EQ(j["end"], "RUN_END_FAULT");  // an enum on the wire, named as in the IDL (and lab.proto)
  EXPECT_EQ(j["window"], "after 0.1 s");
  EXPECT_EQ(j["samples"], 12000u);
  EXPECT_EQ(j["estimator_losses"], 2u);
  EXPECT_EQ(j["theta_latency_p99_us"], 120.0);
  EXPECT_EQ(j["late_hist"][3], 4u);
}

TEST(DdsJson, CommandJson) {
  msg::Command c;
  c.request_id(0xABCDEF);
  c.issuer() = "mrac-lab";
  c.kind(msg::CMD_START_RUN);
  c.config(distinctive_config());
  c.spec(distinctive_spec());
  c.payload(true);
  c.at_k(5000);
  c.label() = "manual, take 2";
  const json j = wire_json(c);
  EXPECT_EQ(j["request_id"], 0xABCDEFu);
  EXPECT_EQ(j["issuer"], "mrac-lab");
  EXPECT_EQ(j["kind"], "CMD_START_RUN");
  EXPECT_EQ(j["config"]["loop"]["harmonics"], 3u);
  EXPECT_EQ(j["spec"]["amplitude_um"], 12.5);
  EXPECT_EQ(j["payload"], true);
  EXPECT_EQ(j["at_k"], 5000u);
  EXPECT_EQ(j["label"], "manual, take 2");
  EXPECT_EQ(csv_record(c).at("label"), "manual, take 2");  // quoted in the file, one cell
}

TEST(DdsJson, CommandReplyJson) {
  msg::CommandReply r;
  r.request_id(42);
  r.issuer() = "mrac-lab";
  r.responder() = "mrac-loop";
  r.kind(msg::CMD_STOP_RUN);
  r.accepted(false);
  r.reason() = "not active";
  r.state(msg::STATE_INACTIVE);
  r.run_id(3);
  r.config_id(2);
  const json j = wire_json(r);
  EXPECT_EQ(j["responder"], "mrac-loop");
  EXPECT_EQ(j["kind"], "CMD_STOP_RUN");
  EXPECT_EQ(j["accepted"], false);
  EXPECT_EQ(j["reason"], "not active");
  EXPECT_EQ(j["state"], "STATE_INACTIVE");
  EXPECT_EQ(j["config_id"], 2u);
}

TEST(DdsJson, AuditEntryJsonAndCsvQuoting) {
  msg::AuditEntry a;
  a.time_unix_ns(1700000000123456789ull);
  a.who() = "alice";
  a.role(msg::ROLE_OPERATOR);
  a.peer() = "ipv4:127.0.0.1:5555";
  a.method() = "StartRun";
  a.request_id() = "req-1";
  a.code() = "FAILED_PRECONDITION";
  a.detail() = "run 3, \"sine\"\nsecond line";
  a.run_id(3);
  a.config_id(1);
  const json j = wire_json(a);
  EXPECT_EQ(j["time_unix_ns"], 1700000000123456789ull);
  EXPECT_EQ(j["who"], "alice");
  EXPECT_EQ(j["code"], "FAILED_PRECONDITION");
  EXPECT_EQ(j["detail"], "run 3, \"sine\"\nsecond line");
  const auto bytes = nd::encode(a);
  std::ostringstream out;
  nd::csv_rows("nanomrac::msg::AuditEntry", bytes.data(), bytes.size(), 1, 2, out);
  EXPECT_EQ(out.str(),
            "1,2,1700000000123456789,alice,ROLE_OPERATOR,ipv4:127.0.0.1:5555,StartRun,req-1,FAILED_PRECONDITION,"
            "\"run 3, \"\"sine\"\"\nsecond line\",3,1\n");
  EXPECT_EQ(csv_record(a).at("detail"), "run 3, \"sine\"\nsecond line");
}

TEST(DdsJson, RecorderStatusJson) {
  msg::RecorderStatus r;
  r.state(msg::STATE_ACTIVE);
  r.reason() = "recording";
  r.directory() = "/var/lib/nanomrac/recordings";
  r.file() = "run-0003.mcap";
  r.run_id(3);
  r.open_files(2);
  r.files_closed(5);
  r.received(1000);
  r.written(990);
  r.lost(10);
  r.bytes(123456789);
  r.error() = "";
  const json j = wire_json(r);
  EXPECT_EQ(j["state"], "STATE_ACTIVE");
  EXPECT_EQ(j["file"], "run-0003.mcap");
  EXPECT_EQ(j["open_files"], 2u);
  EXPECT_EQ(j["lost"], 10u);
  EXPECT_EQ(j["bytes"], 123456789u);
  EXPECT_EQ(j["error"], "");
}

TEST(DdsJson, StringCutInsideAUtf8CharacterIsStillValidJson) {
  msg::NodeStatus n;
  n.reason() = std::string(255, 'a') + "\xC2\xB5m";  // "µm" cut after its first byte by string<256>
  n.node() = "plant \xE2\x80\x94 twin";               // an em dash: valid, kept
  const json j = wire_json(n);
  EXPECT_NO_THROW((void)j.dump());
  EXPECT_EQ(j["reason"], std::string(255, 'a') + "\xEF\xBF\xBD");
  EXPECT_EQ(j["node"], "plant \xE2\x80\x94 twin");
}

// ---- bytes ----

TEST(DdsJson, SampleBlockRoundTripIsBitExact) {
  std::mt19937_64 rng(20240607);
  msg::SampleBlock b;
  b.run_id(rng());
  b.block_seq(rng());
  b.first_k(rng());
  b.count(7);
  b.theta_sequence(rng());
  const auto random_double = [&] {
    double d;
    const std::uint64_t bits = rng();  // any bit pattern: subnormals, NaN payloads, -0 ...
    std::memcpy(&d, &bits, sizeof d);
    return d;
  };
  for (std::size_t i = 0; i < 200; ++i) {
    b.r()[i] = random_double();
    b.y_m()[i] = random_double();
    b.y()[i] = random_double();
    b.u()[i] = random_double();
    b.flags()[i] = static_cast<std::uint32_t>(rng());
  }
  const auto bytes = nd::encode(b);
  ASSERT_GE(bytes.size(), 4u);
  EXPECT_EQ(bytes[0], 0);
  EXPECT_EQ(bytes[1], 1);  // CDR_LE (x86)
  msg::SampleBlock back;
  ASSERT_TRUE(nd::decode(bytes.data(), bytes.size(), back));
  EXPECT_EQ(back.run_id(), b.run_id());
  EXPECT_EQ(back.block_seq(), b.block_seq());
  EXPECT_EQ(back.first_k(), b.first_k());
  EXPECT_EQ(back.count(), 7u);
  EXPECT_EQ(back.theta_sequence(), b.theta_sequence());
  for (std::size_t i = 0; i < 200; ++i) {
    EXPECT_TRUE(same_bits(back.r()[i], b.r()[i])) << i;
    EXPECT_TRUE(same_bits(back.y_m()[i], b.y_m()[i])) << i;
    EXPECT_TRUE(same_bits(back.y()[i], b.y()[i])) << i;
    EXPECT_TRUE(same_bits(back.u()[i], b.u()[i])) << i;
    EXPECT_EQ(back.flags()[i], b.flags()[i]) << i;
  }
  EXPECT_EQ(nd::encode(back), bytes);
}

TEST(DdsJson, BigEndianBytesDecode) {
  msg::DaqSample s;
  s.run_id(0x0102030405060708ull);
  s.k(9);
  s.y(-2.5);
  std::vector<char> buf(64);
  eprosima::fastcdr::FastBuffer fb(buf.data(), buf.size());
  eprosima::fastcdr::Cdr ser(fb, eprosima::fastcdr::Cdr::BIG_ENDIANNESS, eprosima::fastcdr::Cdr::DDS_CDR);
  ser.serialize_encapsulation();
  s.serialize(ser);
  std::vector<std::uint8_t> bytes(buf.begin(), buf.begin() + static_cast<std::ptrdiff_t>(ser.getSerializedDataLength()));
  ASSERT_EQ(bytes[1], 0);  // CDR_BE
  ASSERT_NE(bytes, nd::encode(s));
  const json j = nd::decode_json("nanomrac::msg::DaqSample", bytes.data(), bytes.size());
  EXPECT_EQ(j["run_id"], 0x0102030405060708ull);
  EXPECT_EQ(j["k"], 9u);
  EXPECT_EQ(j["y"], -2.5);
}

// ---- CSV of samples ----

TEST(DdsJson, SampleBlockCsvHasOneRowPerValidSample) {
  msg::SampleBlock b;
  b.run_id(4);
  b.block_seq(17);
  b.first_k(3400);
  b.count(3);
  b.theta_sequence(21);
  const double r[3] = {0.1, 1.0 / 3.0, -1e-300};
  const double ym[3] = {5e-324, 2.0 / 3.0, 123456789.123456789};
  const double y[3] = {-0.0, 1e300, 0.30000000000000004};
  const double u[3] = {3.14159265358979, -9.999999999999999e-5, 7};
  for (int i = 0; i < 3; ++i) {
    b.r()[i] = r[i];
    b.y_m()[i] = ym[i];
    b.y()[i] = y[i];
    b.u()[i] = u[i];
    b.flags()[i] = static_cast<std::uint32_t>(i == 1 ? msg::kFlagThetaApplied : 0);
  }
  b.r()[3] = 99;  // past count: not exported
  const auto bytes = nd::encode(b);
  std::ostringstream out;
  nd::csv_rows("nanomrac::msg::SampleBlock", bytes.data(), bytes.size(), 1000, 2000, out);
  const auto rows = parse_csv(out.str());
  ASSERT_EQ(rows.size(), 3u);
  const auto cols = nd::csv_columns("nanomrac::msg::SampleBlock");
  for (std::size_t i = 0; i < 3; ++i) {
    ASSERT_EQ(rows[i].size(), cols.size());
    EXPECT_EQ(rows[i][0], "1000");
    EXPECT_EQ(rows[i][1], "2000");
    EXPECT_EQ(rows[i][2], "4");
    EXPECT_EQ(rows[i][3], "17");
    EXPECT_EQ(rows[i][4], std::to_string(3400 + i));
    EXPECT_TRUE(same_bits(parse_double(rows[i][5]), r[i])) << rows[i][5];
    EXPECT_TRUE(same_bits(parse_double(rows[i][6]), ym[i])) << rows[i][6];
    EXPECT_TRUE(same_bits(parse_double(rows[i][7]), y[i])) << rows[i][7];
    EXPECT_TRUE(same_bits(parse_double(rows[i][8]), u[i])) << rows[i][8];
    EXPECT_EQ(rows[i][9], i == 1 ? "2" : "0");
    EXPECT_EQ(rows[i][10], "21");
  }
  // count beyond the 200 elements (corrupt): clamped.
  b.count(1000);
  const auto big = nd::encode(b);
  std::ostringstream out2;
  nd::csv_rows("nanomrac::msg::SampleBlock", big.data(), big.size(), 0, 0, out2);
  EXPECT_EQ(parse_csv(out2.str()).size(), 200u);
}

// ---- errors ----

TEST(DdsJson, UnknownTypeNameThrowsNamingIt) {
  const std::uint8_t bytes[8] = {0, 1, 0, 0, 1, 2, 3, 4};
  const auto expect_names = [](const auto& f) {
    try {
      f();
      ADD_FAILURE() << "no throw";
    } catch (const std::invalid_argument& e) {
      EXPECT_NE(std::string(e.what()).find("nanomrac::msg::Nope"), std::string::npos) << e.what();
    }
  };
  expect_names([&] { nd::decode_json("nanomrac::msg::Nope", bytes, sizeof bytes); });
  expect_names([&] { nd::csv_columns("nanomrac::msg::Nope"); });
  std::ostringstream out;
  expect_names([&] { nd::csv_rows("nanomrac::msg::Nope", bytes, sizeof bytes, 0, 0, out); });
  expect_names([&] { nd::max_wire_size("nanomrac::msg::Nope"); });
  EXPECT_TRUE(out.str().empty());
}

TEST(DdsJson, TruncatedOrCorruptBytesDoNotDecode) {
  msg::RunInfo r;
  r.config(distinctive_config());
  r.spec(distinctive_spec());
  const auto bytes = nd::encode(r);
  ASSERT_GT(bytes.size(), 10u);
  try {
    nd::decode_json("nanomrac::msg::RunInfo", bytes.data(), 10);
    FAIL() << "no throw";
  } catch (const std::runtime_error& e) {
    EXPECT_STREQ(e.what(), "cannot decode nanomrac::msg::RunInfo from 10 bytes");
  }
  std::ostringstream out;
  EXPECT_THROW(nd::csv_rows("nanomrac::msg::RunInfo", bytes.data(), 10, 0, 0, out), std::runtime_error);
  EXPECT_TRUE(out.str().empty());
  msg::RunInfo back;
  EXPECT_FALSE(nd::decode(bytes.data(), 10, back));
  EXPECT_FALSE(nd::decode(bytes.data(), bytes.size() - 1, back));
  EXPECT_FALSE(nd::decode(bytes.data(), 0, back));
  EXPECT_FALSE(nd::decode(bytes.data(), 3, back));
  EXPECT_TRUE(nd::decode(bytes.data(), bytes.size(), back));
  EXPECT_EQ(back.config().estimator().gamma()[2], 5e7);
  // A string whose length runs past the end.
  msg::NodeStatus n;
  n.node() = "x";
  auto nb = nd::encode(n);
  nb[4] = 0xFF;  // the length of `node` (little endian)
  nb[5] = 0xFF;
  EXPECT_THROW(nd::decode_json("nanomrac::msg::NodeStatus", nb.data(), nb.size()), std::runtime_error);
  // An encapsulation the generated code does not read (fastcdr throws BadParamException).
  auto bad = nd::encode(msg::DaqSample{});
  bad[1] = 0x10;
  msg::DaqSample s;
  EXPECT_FALSE(nd::decode(bad.data(), bad.size(), s));
  EXPECT_THROW(nd::decode_json("nanomrac::msg::DaqSample", bad.data(), bad.size()), std::runtime_error);
}
