// The gateway's parts without a network: token hashing and lookup, the operator lease
// with a stepped clock, the bounded fan-out queue, the lab API conversions, and the
// recordings directory (names, labels, the MCAP description and its cache).
#include <gtest/gtest.h>

#include <unistd.h>

#include <cmath>
#include <filesystem>
#include <fstream>
#include <limits>
#include <thread>

#include <grpcpp/support/status_code_enum.h>

#include "auth.hpp"
#include "envelope.hpp"
#include "lab/convert.hpp"
#include "lease.hpp"
#include "mcap/mcap.hpp"
#include "recordings.hpp"
#include "stage_link.hpp"
#include "support/field_table.hpp"
#include "idl/nanomrac_fields.h"

namespace gw = nanomrac::gateway;
namespace lab = nanomrac::lab;
using std::chrono::milliseconds;

// The web panel's envelope (envelope.hpp): each channel's least and greatest sample, e = y - y_m
// included; merging two is the envelope of their samples together (a pixel column's band holds
// every sample of its span).
TEST(Envelope, EachChannelsExtremesAndTheirMerge) {
  const double r[5] = {0.0, 1.0, 2.0, 1.0, 0.0}, y[5] = {0.1, 0.9, 2.5, 1.1, -0.2}, ym[5] = {0.0, 1.0, 2.0, 1.5, 0.0};
  const nanomrac::gateway::Envelope a = nanomrac::gateway::envelope_of(1000, 3, r, y, ym);
  EXPECT_EQ(a.first_k, 1000u);
  EXPECT_EQ(a.count, 3u);
  EXPECT_EQ(a.lo[0], 0.0);
  EXPECT_EQ(a.hi[0], 2.0);
  EXPECT_EQ(a.lo[1], 0.1);
  EXPECT_EQ(a.hi[1], 2.5);
  EXPECT_EQ(a.lo[3], 0.9 - 1.0);  // e at k = 1001
  EXPECT_EQ(a.hi[3], 2.5 - 2.0);
  nanomrac::gateway::Envelope b = nanomrac::gateway::envelope_of(1003, 2, r + 3, y + 3, ym + 3);
  nanomrac::gateway::Envelope all = a;
  all.merge(b);
  const nanomrac::gateway::Envelope whole = nanomrac::gateway::envelope_of(1000, 5, r, y, ym);
  EXPECT_EQ(all.first_k, whole.first_k);
  EXPECT_EQ(all.count, whole.count);
  EXPECT_EQ(all.lo, whole.lo);
  EXPECT_EQ(all.hi, whole.hi);
  EXPECT_EQ(all.lo[3], 1.1 - 1.5);
  nanomrac::gateway::Envelope empty;
  empty.merge(b);
  EXPECT_EQ(empty.first_k, 1003u);
  EXPECT_EQ(nanomrac::gateway::envelope_of(7, 0, r, y, ym).count, 0u);
}

TEST(Auth, Sha256OfKnownVectors) {
  // FIPS 180-2 examples.
  EXPECT_EQ(gw::sha256_hex("abc"), "ba7816bf8f01cfea414140de5dae2223b00361a396177a9cb410ff61f20015ad");
  EXPECT_EQ(gw::sha256_hex(""), "e3b0c44298fc1c149afbf4c8996fb92427ae41e4649b934ca495991b7852b855");
}

TEST(Auth, ConstantTimeEqual) {
  EXPECT_TRUE(gw::constant_time_equal("abcd", "abcd"));
  EXPECT_FALSE(gw::constant_time_equal("abcd", "abce"));
  EXPECT_FALSE(gw::constant_time_equal("abcd", "abc"));
}

TEST(Auth, TokenFileLookupAndRoles) {
  const std::string text = "# comment\nalice admin sha256:" + gw::sha256_hex("t-alice") + "\n\nbob viewer sha256:" +
                           gw::sha256_hex("t-bob") + "  # trailing\n";
  const auto s = gw::TokenStore::from_text(text, "tokens");
  EXPECT_EQ(s.size(), 2u);
  const auto a = s.find("t-alice");
  ASSERT_TRUE(a);
  EXPECT_EQ(a->name, "alice");
  EXPECT_EQ(a->role, gw::Role::kAdmin);
  EXPECT_EQ(s.find("t-bob")->role, gw::Role::kViewer);
  EXPECT_FALSE(s.find("t-carol"));
  EXPECT_FALSE(s.find(""));
  EXPECT_FALSE(s.find(gw::sha256_hex("t-alice")));  // the hash itself is not a token
}

TEST(Auth, BadTokenFilesNameTheLine) {
  const std::string h = gw::sha256_hex("x");
  auto err = [](const std::string& text) {
    try {
      gw::TokenStore::from_text(text, "f");
    } catch (const std::invalid_argument& e) {
      return std::string(e.what());
    }
    return std::string("no error");
  };
  EXPECT_NE(err("alice root sha256:" + h).find("f:1: role 'root' is unknown"), std::string::npos);
  EXPECT_NE(err("alice admin " + h).find("f:1: expected"), std::string::npos);
  EXPECT_NE(err("a admin sha256:" + h + "\na viewer sha256:" + gw::sha256_hex("y")).find("f:2: name 'a' given twice"),
            std::string::npos);
  EXPECT_NE(err("a admin sha256:" + h + "\nb viewer sha256:" + h).find("f:2: the same token hash"), std::string::npos);
  EXPECT_NE(err("# nothing\n").find("no tokens"), std::string::npos);
}

TEST(Auth, BearerHeader) {
  EXPECT_EQ(gw::bearer_token("Bearer abc"), "abc");
  EXPECT_EQ(gw::bearer_token("bearer abc"), "");
  EXPECT_EQ(gw::bearer_token("Bearer "), "");
  EXPECT_EQ(gw::bearer_token("abc"), "");
}

TEST(Lease, ContentionExpiryRenewReleaseBreak) {
  gw::LeaseManager m;
  const auto t0 = gw::LeaseManager::Clock::now();
  EXPECT_NE(m.check("alice", t0).find("acquire it first"), std::string::npos);
  const auto a = m.acquire("alice", 10, t0);
  ASSERT_TRUE(a.ok);
  EXPECT_EQ(a.lease.lease_id.size(), 32u);
  EXPECT_EQ(m.check("alice", t0), "");
  const auto b = m.acquire("bob", 10, t0 + std::chrono::seconds(1));
  EXPECT_FALSE(b.ok);
  EXPECT_NE(b.error.find("held by 'alice' for 9.0 s more"), std::string::npos);
  EXPECT_TRUE(b.lease.lease_id.empty());  // bob does not see alice's handle
  EXPECT_NE(m.check("bob", t0).find("'alice'"), std::string::npos);
  EXPECT_FALSE(m.renew("bob", a.lease.lease_id, 10, t0).ok);
  EXPECT_TRUE(m.renew("alice", a.lease.lease_id, 10, t0 + std::chrono::seconds(9)).ok);  // now until 19 s
  EXPECT_TRUE(m.view("x", t0 + std::chrono::seconds(18)).held);
  EXPECT_FALSE(m.view("x", t0 + std::chrono::seconds(19)).held);  // expired: frees itself
  EXPECT_TRUE(m.acquire("bob", 5, t0 + std::chrono::seconds(20)).ok);
  EXPECT_FALSE(m.release("alice", a.lease.lease_id, t0 + std::chrono::seconds(20)).ok);
  const auto broken = m.break_lease(t0 + std::chrono::seconds(21));
  EXPECT_EQ(broken.lease.holder, "bob");
  EXPECT_FALSE(m.view("bob", t0 + std::chrono::seconds(21)).held);
  EXPECT_FALSE(m.acquire("alice", 0.5, t0).ok);     // ttl below 1 s
  EXPECT_FALSE(m.acquire("alice", std::nan(""), t0).ok);
  EXPECT_NE(m.acquire("alice", 1e6, t0).error.find("[1, 3600]"), std::string::npos);
}

TEST(Lease, AcquiringAgainExtendsTheSameLease) {
  gw::LeaseManager m;
  const auto t0 = gw::LeaseManager::Clock::now();
  const auto a = m.acquire("alice", 5, t0);
  const auto b = m.acquire("alice", 5, t0 + std::chrono::seconds(4));
  EXPECT_EQ(a.lease.lease_id, b.lease.lease_id);
  EXPECT_TRUE(m.view("alice", t0 + std::chrono::seconds(8)).held);
}

TEST(Subscription, BoundedQueueReportsTheGapOnTheNextItem) {
  gw::Subscription<int> s(7, 0, 3, 0);
  for (int i = 0; i < 10; ++i) s.push(std::make_shared<const int>(i), 200, 200u * i);
  EXPECT_EQ(s.dropped_total(), 7u);
  for (int i = 0; i < 3; ++i) {
    auto e = s.pop(milliseconds(0));
    ASSERT_TRUE(e);
    EXPECT_EQ(*e->item, i);
    EXPECT_FALSE(e->gap.any());
  }
  s.push(std::make_shared<const int>(10), 200, 2000);
  auto e = s.pop(milliseconds(0));
  ASSERT_TRUE(e);
  EXPECT_EQ(*e->item, 10);
  EXPECT_EQ(e->gap.items, 7u);
  EXPECT_EQ(e->gap.samples, 1400u);
  EXPECT_EQ(e->gap.from_k, 600u);
  EXPECT_STREQ(e->gap.cause, "slow-client");
  EXPECT_FALSE(s.pop(milliseconds(1)));
}

TEST(Subscription, UnboundTakesTheNextRun) {
  gw::Subscription<int> s(0, 41, 8, 0);
  EXPECT_FALSE(s.accepts(41));  // the run before the subscription
  EXPECT_TRUE(s.accepts(42));
  EXPECT_FALSE(s.accepts(43));  // bound now
  EXPECT_EQ(s.run_id(), 42u);
}

TEST(LabConvert, ConfigurationRoundTripIsLossless) {
  nanomrac::config::ServiceConfig c;
  c.estimator.law.kind = nanomrac::estimation::LawKind::kGradient;
  c.estimator.law.gamma = {1.25e6, 33.3, 7.77e7};
  c.estimator.map_every = 20;
  c.theta_delay = 800;
  c.loop.clock = nanomrac::config::LoopSettings::Clock::kRealtime;
  c.loop.daq = nanomrac::config::LoopSettings::Daq::kTwin;  // realtime over DDS is refused
  c.loop.guard.max_error_um = 1.5;
  c.twin.seed = 99;
  const auto m = lab::to_proto(c, 5);
  const auto back = lab::from_proto(m);
  EXPECT_EQ(lab::to_proto(back, 5).SerializeAsString(), m.SerializeAsString());
  EXPECT_EQ(back.estimator.law.gamma[1], 33.3);
  EXPECT_EQ(back.theta_delay, 800);
  EXPECT_EQ(back.estimator.spec.omega_c, c.estimator.spec.omega_c);
}

// Every field of common/config/fields.def, moved off its default (ints + 1, doubles + 0.5,
// booleans flipped), crosses the proto both ways with its value.
TEST(LabConvert, EveryFieldOfTheTableTravelsThroughTheProto) {
  nanomrac::config::ServiceConfig c;
  const nanomrac::config::ServiceConfig defaults;
  nanomrac::test::bump_every_field(c);
  const auto back = lab::from_proto(lab::to_proto(c, 5));
  // A wire key comes back from the proto; a local one is the base's (here the defaults).
#define NANOMRAC_CHECK(name, ref, wire)                                                        \
  {                                                                                            \
    const auto v = NANOMRAC_TEST_VALUE(c, ref);                                                \
    EXPECT_FALSE(v == NANOMRAC_TEST_VALUE(defaults, ref)) << name;                             \
    EXPECT_TRUE(NANOMRAC_TEST_VALUE(back, ref) == (wire ? v : NANOMRAC_TEST_VALUE(defaults, ref))) << name; \
  }
#include "support/every_key.def"
#undef NANOMRAC_CHECK
}

// The configuration's enums cross both wires as numbers (config/enums.hpp: position + 1):
// the IDL's and lab.proto's enumerators at those numbers must be PREFIX_ + the YAML text in
// capitals ("least-squares" -> LAW_LEAST_SQUARES), and neither wire may have more.
namespace {
template <class E>
void expect_wire_names(const char* prefix, std::vector<std::string> idl, const google::protobuf::EnumDescriptor* proto) {
  constexpr auto& all = nanomrac::config::Enumerators<E>::kAll;
  ASSERT_EQ(idl.size(), std::size(all) + 1) << prefix << ": the IDL's enumerators";
  ASSERT_EQ(proto->value_count(), static_cast<int>(std::size(all)) + 1) << prefix << ": lab.proto's enumerators";
  EXPECT_EQ(idl[0], std::string(prefix) + "UNSPECIFIED");
  for (E e : all) {
    std::string want = prefix;
    for (const char* p = nanomrac::config::text(e); *p; ++p) want += *p == '-' ? '_' : static_cast<char>(std::toupper(*p));
    const int n = nanomrac::config::wire_number(e);
    EXPECT_EQ(idl[static_cast<std::size_t>(n)], want) << "IDL number " << n;
    ASSERT_NE(proto->FindValueByNumber(n), nullptr) << want;
    EXPECT_EQ(proto->FindValueByNumber(n)->name(), want) << "lab.proto number " << n;
  }
}
#define NANOMRAC_NAME(e) #e,
#define NANOMRAC_IDL_NAMES(E) std::vector<std::string>{NANOMRAC_IDL_ENUMERATORS_##E(NANOMRAC_NAME)}
}  // namespace

TEST(Enums, WireNamesAreTheDomainTexts) {
  namespace v1 = lab::v1;
  expect_wire_names<nanomrac::estimation::LawKind>("LAW_", NANOMRAC_IDL_NAMES(Law), v1::Law_descriptor());
  expect_wire_names<nanomrac::estimation::PrefilterSpec::Kind>("PREFILTER_", NANOMRAC_IDL_NAMES(Prefilter),
                                                               v1::Prefilter_descriptor());
  expect_wire_names<nanomrac::twin::TwinParams::Mode>("TWIN_MODE_", NANOMRAC_IDL_NAMES(TwinMode), v1::TwinMode_descriptor());
  expect_wire_names<nanomrac::loop::Clock>("CLOCK_MODE_", NANOMRAC_IDL_NAMES(ClockMode), v1::ClockMode_descriptor());
  expect_wire_names<nanomrac::config::LoopSettings::Daq>("DAQ_", NANOMRAC_IDL_NAMES(Daq), v1::Daq_descriptor());
  expect_wire_names<nanomrac::loop::ReferenceKind>("REFERENCE_", NANOMRAC_IDL_NAMES(Reference), v1::Reference_descriptor());
  expect_wire_names<nanomrac::scan::SlowMode>("SLOW_MODE_", NANOMRAC_IDL_NAMES(SlowMode), v1::SlowMode_descriptor());
  expect_wire_names<nanomrac::loop::StageAxis>("STAGE_AXIS_", NANOMRAC_IDL_NAMES(StageAxis), v1::StageAxis_descriptor());
  expect_wire_names<nanomrac::twin::SurfaceParams::Kind>("SURFACE_KIND_", NANOMRAC_IDL_NAMES(SurfaceKind),
                                                         v1::SurfaceKind_descriptor());
}
#undef NANOMRAC_IDL_NAMES
#undef NANOMRAC_NAME

// Every run key but the preset (a proto run starts from it) comes back from the proto.
TEST(LabConvert, EveryRunKeyTravelsThroughTheProto) {
  const nanomrac::loop::RunSpec defaults;
  nanomrac::loop::RunSpec run;
  nanomrac::test::bump_every_run_key(run, /*keep_preset=*/true);
  const auto back = lab::from_proto(lab::to_proto(run), "spec");
#define NANOMRAC_RUN(key, ref, unit, range, doc)                                                  \
  if (std::string(#key) != "preset") {                                                            \
    const auto v = NANOMRAC_TEST_RUN_VALUE(run, ref);                                             \
    EXPECT_FALSE(v == NANOMRAC_TEST_RUN_VALUE(defaults, ref)) << #key;                            \
    EXPECT_TRUE(NANOMRAC_TEST_RUN_VALUE(back, ref) == v) << #key;                                 \
  }
#include "config/run_fields.def"
}

TEST(LabConvert, UnsetFieldsAreThePapersDefaults) {
  const auto c = lab::from_proto(lab::v1::Configuration{});
  const nanomrac::config::ServiceConfig d;
  EXPECT_EQ(lab::to_proto(c).SerializeAsString(), lab::to_proto(d).SerializeAsString());
}

TEST(LabConvert, ChecksNameTheField) {
  lab::v1::Configuration m;
  m.mutable_loop()->mutable_guard()->set_max_error_ms(std::numeric_limits<double>::quiet_NaN());
  try {
    lab::from_proto(m, "source.config");
    FAIL();
  } catch (const std::invalid_argument& e) {
    EXPECT_STREQ(e.what(), "source.config.loop.guard.max_error_ms = nan is not a finite number");
  }
  m.Clear();
  m.mutable_estimator()->add_gamma(1);
  EXPECT_THROW(lab::from_proto(m), std::invalid_argument);
  m.Clear();
  m.mutable_estimator()->set_kappa(-1);
  try {
    lab::from_proto(m);
    FAIL();
  } catch (const std::invalid_argument& e) {
    EXPECT_NE(std::string(e.what()).find("config.estimator.kappa"), std::string::npos) << e.what();
  }
}

TEST(LabConvert, RunSpecRoundTripAndErrors) {
  auto s = nanomrac::loop::preset("stationary-3");
  s.duration_s = 2.5;
  s.initial_estimate = nanomrac::control::PlantParameters{2e6, 100, 2e7};
  const auto back = lab::from_proto(lab::to_proto(s));
  EXPECT_EQ(back.name, "stationary-3");
  EXPECT_EQ(back.amplitude_um, s.amplitude_um);
  EXPECT_TRUE(std::isinf(back.change_time_s));
  EXPECT_EQ(back.initial_estimate->a1, 100);
  lab::v1::RunSpec m;
  m.set_amplitude_um(500);
  try {
    lab::from_proto(m);
    FAIL();
  } catch (const std::invalid_argument& e) {
    EXPECT_EQ(std::string(e.what()).rfind("spec.amplitude_um = 500", 0), 0u) << e.what();
  }
}

TEST(LabConvert, RunNames) {
  EXPECT_EQ(lab::parse_run_name("runs/17", "name"), 17u);
  EXPECT_EQ(lab::parse_run_name("", "name"), 0u);
  EXPECT_EQ(lab::parse_run_name("runs/current", "name"), 0u);
  EXPECT_EQ(lab::parse_run_name("runs/latest", "name"), 0u);
  EXPECT_TRUE(lab::names_latest_run("runs/latest"));
  EXPECT_FALSE(lab::names_latest_run(""));  // "" is the active run, else the next: not the last
  EXPECT_EQ(lab::parse_run_name("1798149022074035", "name"), 1798149022074035u) << "a bare id, as listings print it";
  for (const char* bad : {"runs/", "runs/0", "runs/x1", "run/1", "runs/99999999999999999999999", "0", "latest", "-3"})
    EXPECT_THROW(lab::parse_run_name(bad, "name"), std::invalid_argument) << bad;
}

TEST(LabConvert, StatusCodeNamesMatchGrpc) {
  EXPECT_STREQ(lab::status_code_name(static_cast<int>(grpc::StatusCode::OK)), "OK");
  EXPECT_STREQ(lab::status_code_name(static_cast<int>(grpc::StatusCode::INVALID_ARGUMENT)), "INVALID_ARGUMENT");
  EXPECT_STREQ(lab::status_code_name(static_cast<int>(grpc::StatusCode::FAILED_PRECONDITION)), "FAILED_PRECONDITION");
  EXPECT_STREQ(lab::status_code_name(static_cast<int>(grpc::StatusCode::UNAVAILABLE)), "UNAVAILABLE");
  EXPECT_STREQ(lab::status_code_name(static_cast<int>(grpc::StatusCode::UNAUTHENTICATED)), "UNAUTHENTICATED");
  EXPECT_STREQ(lab::status_code_name(99), "UNKNOWN");
  EXPECT_EQ(lab::random_hex_id().size(), 32u);
  EXPECT_NE(lab::random_hex_id(), lab::random_hex_id());
}

TEST(Recordings, NamesAreFilesOfTheDirectoryOnly) {
  EXPECT_EQ(gw::parse_recording_name("recordings/run-000001-20250101T000000Z.mcap", "name"),
            "run-000001-20250101T000000Z.mcap");
  EXPECT_EQ(gw::recording_name("a.mcap"), "recordings/a.mcap");
  for (const char* bad : {"recordings/../x.mcap", "recordings/a/b.mcap", "recordings/..mcap", "recordings/x..mcap",
                          "recordings/.mcap", "recordings/.hidden.mcap", "recordings/x.txt", "recordings/x.mcap.tmp",
                          "recordings/", "x.mcap", "/etc/passwd", "recordings//x.mcap", "recordings/a\\b.mcap",
                          "runs/1", ""}) {
    try {
      gw::parse_recording_name(bad, "name");
      ADD_FAILURE() << "accepted " << bad;
    } catch (const std::invalid_argument& e) {
      EXPECT_EQ(std::string(e.what()).rfind("name", 0), 0u) << e.what();
    }
  }
  EXPECT_THROW(gw::parse_recording_name(std::string("recordings/a\0b.mcap", 19), "name"), std::invalid_argument);
  EXPECT_THROW(gw::parse_recording_name("recordings/" + std::string(300, 'a') + ".mcap", "name"), std::invalid_argument);
}

TEST(Recordings, Labels) {
  EXPECT_EQ(gw::check_recording_label("", "label", "manual"), "manual");
  EXPECT_EQ(gw::check_recording_label("", "label", ""), "");
  EXPECT_EQ(gw::check_recording_label("bench_A-2", "label", "manual"), "bench_A-2");
  EXPECT_EQ(gw::check_recording_label(std::string(48, 'x'), "label", "manual"), std::string(48, 'x'));
  for (const std::string& bad : {std::string(49, 'x'), std::string("a b"), std::string("../x"), std::string("x/y"),
                                std::string("\xc3\xa9t\xc3\xa9"), std::string("a.b")}) {
    try {
      gw::check_recording_label(bad, "label", "manual");
      ADD_FAILURE() << "accepted " << bad;
    } catch (const std::invalid_argument& e) {
      EXPECT_EQ(std::string(e.what()).rfind("label = ", 0), 0u) << e.what();
    }
  }
}

TEST(Recordings, RepliesLoseTheirDirectories) {
  EXPECT_EQ(gw::strip_directories("recording into /var/rec/bench-20250101T000000Z.mcap"),
            "recording into bench-20250101T000000Z.mcap");
  const std::string closed = "closed /d/a-1.mcap (12 messages), /d/b.mcap (3 messages)";
  EXPECT_EQ(gw::strip_directories(closed), "closed a-1.mcap (12 messages), b.mcap (3 messages)");
  EXPECT_EQ(gw::mcap_file_names(closed), (std::vector<std::string>{"a-1.mcap", "b.mcap"}));
  EXPECT_EQ(gw::strip_directories("refused: already recording 'x' into rel/dir/x-1.mcap"),
            "refused: already recording 'x' into x-1.mcap");
  EXPECT_EQ(gw::strip_directories("no file here"), "no file here");
  EXPECT_TRUE(gw::mcap_file_names("nothing .mcapx").empty());
}

TEST(Recordings, ListDescribeAndCache) {
  namespace fs = std::filesystem;
  const fs::path dir = fs::temp_directory_path() / ("nanomrac-gw-rec-" + std::to_string(::getpid()));
  fs::remove_all(dir);
  gw::RecordingStore none("");
  EXPECT_FALSE(none.configured());
  gw::RecordingStore store(dir.string());
  EXPECT_TRUE(store.list().empty());  // not there yet: nothing recorded
  fs::create_directories(dir);
  {
    nanomrac::mcap::WriterOptions o;
    o.sync = false;
    nanomrac::mcap::Writer w((dir / "run-000007-20250101T000000Z.mcap").string(), o);
    w.add_schema({1, "S", "omgidl", "struct S {};"});
    w.add_channel({1, 1, "nanomrac/samples", "cdr", {}});
    w.write_metadata({"recording", {{"mode", "run"}, {"label", ""}, {"run_id", "7"}, {"started_utc", "2025-01-01T00:00:00Z"}}});
    const std::uint8_t b[3] = {1, 2, 3};
    w.write(nanomrac::mcap::MessageView{1, 1, 1000, 1000, b, 3});
    w.write(nanomrac::mcap::MessageView{1, 2, 5000, 5000, b, 3});
    w.write_metadata({"summary", {{"end", "completed"}, {"rmse_um", "0.125"}}});
    w.close();
  }
  std::unique_ptr<nanomrac::mcap::Writer> open;
  {
    nanomrac::mcap::WriterOptions o;
    o.sync = false;
    open = std::make_unique<nanomrac::mcap::Writer>((dir / "bench-20250101T000001Z.mcap").string(), o);
    open->add_schema({1, "S", "omgidl", "struct S {};"});
    open->add_channel({1, 1, "nanomrac/samples", "cdr", {}});
    open->write_metadata({"recording", {{"mode", "manual"}, {"label", "bench"}, {"run_id", "0"}}});
    open->flush();
  }
  std::ofstream(dir / "notes.txt") << "x";
  std::ofstream(dir / ".partial.mcap") << "x";
  std::ofstream(dir / "junk.mcap") << "not an mcap file";
  fs::create_symlink("/etc/hostname", dir / "link.mcap");
  fs::create_directory(dir / "sub.mcap");
  // Newest first is by modification time: set apart here (a pause between the writes would
  // rest on the file system's time resolution).
  const auto t0 = fs::file_time_type::clock::now();
  fs::last_write_time(dir / "run-000007-20250101T000000Z.mcap", t0 - std::chrono::seconds(2));
  fs::last_write_time(dir / "bench-20250101T000001Z.mcap", t0 - std::chrono::seconds(1));
  fs::last_write_time(dir / "junk.mcap", t0);

  const auto files = store.list();
  ASSERT_EQ(files.size(), 3u);  // the two recordings and junk.mcap; no text, hidden file, link or directory
  EXPECT_EQ(files[0].file_name, "junk.mcap");  // newest first
  EXPECT_EQ(files[2].file_name, "run-000007-20250101T000000Z.mcap");
  const auto run = store.describe(files[2]);
  EXPECT_TRUE(run.complete);
  EXPECT_EQ(run.run_id, 7u);
  EXPECT_EQ(run.mode, "run");
  EXPECT_EQ(run.end, "completed");
  EXPECT_EQ(run.rmse_um, 0.125);
  EXPECT_EQ(run.message_count, 2u);
  EXPECT_EQ(run.start_ns, 1000);
  EXPECT_EQ(run.end_ns, 5000);
  EXPECT_EQ(run.started_utc, "2025-01-01T00:00:00Z");
  EXPECT_TRUE(run.problem.empty()) << run.problem;
  const auto manual = store.describe(files[1]);
  EXPECT_FALSE(manual.complete);
  EXPECT_EQ(manual.mode, "manual");
  EXPECT_EQ(manual.label, "bench");
  EXPECT_EQ(manual.run_id, 0u);
  EXPECT_TRUE(std::isnan(manual.rmse_um));
  const auto junk = store.describe(files[0]);
  EXPECT_FALSE(junk.complete);
  EXPECT_NE(junk.problem.find("not an MCAP file"), std::string::npos) << junk.problem;
  EXPECT_EQ(junk.problem.find(dir.string()), std::string::npos) << "a server path in " << junk.problem;
  EXPECT_EQ(store.cached(), 3u);

  // Cached by (name, size, mtime): the same answer without reading, a new one after a change.
  const auto again = store.describe(files[2]);
  EXPECT_EQ(again.message_count, 2u);
  // A recording still being written (modified within kWriting, not closed) is never read
  // whole: its head's metadata with the size it has now; once closed (MCAP's magic at its
  // end), read whole at once.
  const std::uint64_t scans = store.scans();
  EXPECT_EQ(manual.message_count, 0u);
  const std::uint8_t more[3] = {4, 5, 6};
  open->write(nanomrac::mcap::MessageView{1, 1, 7000, 7000, more, 3});
  open->flush();
  const auto grown = store.stat("bench-20250101T000001Z.mcap");
  ASSERT_TRUE(grown);
  ASSERT_GT(grown->size, files[1].size);
  const auto growing = store.describe(*grown);
  EXPECT_EQ(store.scans(), scans) << "a recording being written was read whole";
  EXPECT_EQ(growing.file.size, grown->size);
  EXPECT_FALSE(growing.complete);
  EXPECT_EQ(growing.label, "bench");
  open->close();
  const auto closed = store.stat("bench-20250101T000001Z.mcap");
  ASSERT_TRUE(closed);
  EXPECT_NE(closed->size, files[1].size);
  const auto now_closed = store.describe(*closed);
  EXPECT_TRUE(now_closed.complete);
  EXPECT_EQ(now_closed.message_count, 1u);
  EXPECT_EQ(store.scans(), scans + 1);
  EXPECT_FALSE(store.stat("link.mcap"));
  EXPECT_FALSE(store.stat("missing.mcap"));
  fs::remove(dir / "junk.mcap");
  EXPECT_EQ(store.list().size(), 2u);
  EXPECT_EQ(store.cached(), 2u);  // forgotten with its file
  fs::remove_all(dir);
}

// ---- failed authentications: rate limit and lockout (services/gateway/auth.hpp)

TEST(AuthGuard, LocksAHostOutAfterTheBoundAndForgetsItAfterTheLockout) {
  using namespace std::chrono_literals;
  gw::AuthPolicy p;
  p.max_failures = 5;
  p.window = 60s;
  p.lockout = 30s;
  p.audited_per_window = 2;
  gw::AuthGuard g(p);
  const auto t0 = gw::AuthGuard::Clock::now();
  for (int i = 1; i < 5; ++i) {
    const auto f = g.fail("ipv4:198.18.0.9", t0 + std::chrono::seconds(i));
    EXPECT_EQ(f.count, i);
    EXPECT_EQ(f.audit, i <= p.audited_per_window);
    EXPECT_FALSE(f.locked);
    EXPECT_EQ(g.locked_for("ipv4:198.18.0.9", t0 + std::chrono::seconds(i)), 0.0);
  }
  EXPECT_TRUE(g.fail("ipv4:198.18.0.9", t0 + 5s).locked);
  EXPECT_NEAR(g.locked_for("ipv4:198.18.0.9", t0 + 6s), 29.0, 1e-6);
  EXPECT_EQ(g.locked_for("ipv4:198.18.0.10", t0 + 6s), 0.0) << "another host is not locked out";
  EXPECT_EQ(g.locked_for("ipv4:198.18.0.9", t0 + 36s), 0.0) << "the lockout ends";
  // Failures spread wider than the window never lock out.
  gw::AuthGuard slow(p);
  for (int i = 0; i < 50; ++i) EXPECT_FALSE(slow.fail("h", t0 + std::chrono::seconds(16 * i)).locked) << i;
}

TEST(AuthGuard, PeerHostDropsThePort) {
  EXPECT_EQ(gw::peer_host("ipv4:127.0.0.1:54321"), "ipv4:127.0.0.1");
  EXPECT_EQ(gw::peer_host("ipv6:[::1]:50051"), "ipv6:[::1]");
  EXPECT_EQ(gw::peer_host("unix:/tmp/s"), "unix:/tmp/s");
}
