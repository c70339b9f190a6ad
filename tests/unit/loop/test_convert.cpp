// Message <-> domain conversions are lossless: a configuration and a run spec that
// crossed DDS run exactly the same experiment (the offline run is bit for bit the same).
#include <cstring>
#include <functional>

#include <gtest/gtest.h>

#include "config/fields.hpp"
#include "config/service_config.hpp"
#include "dds/convert.hpp"
#include "sim/experiment.hpp"
#include "support/field_table.hpp"

namespace nd = nanomrac::dds;

TEST(Convert, ConfigurationAndRunSpecRoundTripsRunTheSameExperiment) {
  auto cfg = nanomrac::config::parse_service_config(
      "experiment: {name: payload-step, duration: 0.3, change_time: 0.1, reference: sine, adapt: false,\n"
      "             initial_estimate: [2.1e6, 120, 20e6]}\n"
      "design: {fc: 1050, fm: 880, fl: 910}\n"
      "estimator: {law: gradient, map_every: 20, theta_delay: 600, kappa: 3, gamma: [4e6, 40, 4e7], dead_zone: 0.01}\n"
      "twin: {mode: twin, seed: 9}\n"
      "loop: {clock: freerun, daq: twin, anti_windup: true, harmonics: 3, safe_u: 0.5}\n",
      "test");
  const auto m = nd::to_msg(cfg, 5);
  const auto back = nd::from_msg(m);
  const auto spec = nd::from_msg(nd::to_msg(cfg.run));
  EXPECT_EQ(m.config_id(), 5u);
  EXPECT_EQ(back.loop.clock, nanomrac::config::LoopSettings::Clock::kFreerun);
  EXPECT_EQ(back.loop.harmonics, 3);
  EXPECT_EQ(back.theta_delay, 600);
  EXPECT_FALSE(spec.adapt);
  ASSERT_TRUE(spec.initial_estimate.has_value());
  auto a = nanomrac::sim::from_config(cfg, cfg.run);
  auto b = nanomrac::sim::from_config(back, spec);
  a.record_every = b.record_every = 1;
  const auto ra = nanomrac::sim::run(a), rb = nanomrac::sim::run(b);
  ASSERT_FALSE(ra.diverged) << ra.diverged_what;
  ASSERT_EQ(ra.trace.y.size(), rb.trace.y.size());
  EXPECT_EQ(0, std::memcmp(ra.trace.y.data(), rb.trace.y.data(), ra.trace.y.size() * sizeof(double)));
  EXPECT_EQ(0, std::memcmp(ra.trace.b0.data(), rb.trace.b0.data(), ra.trace.b0.size() * sizeof(double)));
  // Frozen adaptation: the estimate never moves from the initial one.
  EXPECT_EQ(ra.final_estimate.b0, 2.1e6);
}

TEST(Convert, UnknownEnumValuesAreNamed) {
  auto m = nd::to_msg(nanomrac::config::ServiceConfig{});
  m.estimator().law(static_cast<nanomrac::msg::Law>(7));  // no such enumerator
  try {
    (void)nd::from_msg(m);
    FAIL();
  } catch (const std::invalid_argument& e) {
    EXPECT_NE(std::string(e.what()).find("estimator.law"), std::string::npos) << e.what();
  }
  auto s = nd::to_msg(nanomrac::loop::RunSpec{});
  s.clock(static_cast<nanomrac::msg::ClockMode>(9));
  EXPECT_THROW((void)nd::from_msg(s), std::invalid_argument);
}

TEST(Config, TheRunIsItsOwnSectionAndBadKeysAreNamed) {
  try {
    (void)nanomrac::config::parse_service_config("estimator: {initial_estimate_scale: 0.7}\n", "t.yaml");
    FAIL();
  } catch (const std::invalid_argument& e) {
    EXPECT_NE(std::string(e.what()).find("estimator.initial_estimate_scale: unknown key"), std::string::npos) << e.what();
  }
  const auto c = nanomrac::config::parse_service_config("experiment: {initial_estimate_scale: 0.7}\n", "t.yaml");
  EXPECT_DOUBLE_EQ(c.run.initial_estimate_scale, 0.7);
  auto bad = c;
  bad.loop.safe_u = 11.0;
  try {
    nanomrac::config::validate(bad);
    FAIL();
  } catch (const std::invalid_argument& e) {
    EXPECT_NE(std::string(e.what()).find("loop.safe_u = 11"), std::string::npos) << e.what();
  }
}

// to_yaml (the configuration a recording attaches) reads back to the same values: every
// key, the doubles to the last bit, and the same offline run.
TEST(Config, ToYamlReadsBackToTheSameConfiguration) {
  auto cfg = nanomrac::config::parse_service_config(
      "experiment: {name: payload-step, duration: 0.2, change_time: 0.1, reference: sine, adapt: false,\n"
      "             initial_estimate: [2.1e6, 120.3, 20.7e6], initial_estimate_scale: 0.9}\n"
      "design: {fc: 1050.5, fm: 880.25, fl: 910.125, fs: 40000}\n"
      "estimator: {law: least-squares, prefilter: none, map_every: 20, theta_delay: 600, kappa: 3.3, alpha0: 0.002,\n"
      "            gamma: [4.1e6, 40.7, 4.3e7], projection: true, dead_zone: 0.01}\n"
      "twin: {mode: ideal, seed: 9}\n"
      "loop: {clock: realtime, daq: twin, anti_windup: true, harmonics: 3, harmonic_rate: 12.5, harmonic_first: 3,\n"
      "       safe_u: 0.5, daq_timeout_ms: 1234, estimator_timeout_ms: 2345, status_period_ms: 150,\n"
      "       guard: {max_error_um: 1.5, max_error_ms: 25, max_position_um: 40, max_saturation_ms: 90},\n"
      "       rt: {lock_memory: false, cpu: 1, priority: 70, spin_us: 2.5}}\n"
      "dds: {domain: 17, transport: shm, security: {dir: /etc/nanomrac/dds-pki, identity: loop}}\n",
      "test");
  cfg.run.change_time_s = 1.0 / 30.0;  // not a short decimal, inside the 0.2 s run
  const std::string y = nanomrac::config::to_yaml(cfg, cfg.run);
  const auto back = nanomrac::config::parse_service_config(y, "to_yaml");
  EXPECT_EQ(nanomrac::config::to_yaml(back, back.run), y) << y;
  EXPECT_EQ(back.run.change_time_s, 1.0 / 30.0);
  EXPECT_EQ(back.estimator.law.gamma, cfg.estimator.law.gamma);
  EXPECT_EQ(back.estimator.spec.omega_c, cfg.estimator.spec.omega_c);
  EXPECT_EQ(back.loop.rt.spin_us, 2.5);
  EXPECT_EQ(back.loop.guard.max_saturation_ms, 90);
  EXPECT_EQ(back.dds.transport, "shm");
  EXPECT_EQ(back.dds.security_dir, "/etc/nanomrac/dds-pki");
  EXPECT_EQ(back.dds.security_identity, "loop");
  ASSERT_TRUE(back.run.initial_estimate.has_value());
  EXPECT_EQ(back.run.initial_estimate->a1, 120.3);
  const auto a = nanomrac::sim::run(nanomrac::sim::from_config(cfg, cfg.run));
  const auto b = nanomrac::sim::run(nanomrac::sim::from_config(back, back.run));
  EXPECT_EQ(a.tracking.rmse_um, b.tracking.rmse_um);
  EXPECT_EQ(a.final_estimate.b0, b.final_estimate.b0);
  // A run that never changes payload: inf is written as YAML's .inf and read back.
  cfg.run.change_time_s = std::numeric_limits<double>::infinity();
  EXPECT_TRUE(std::isinf(nanomrac::config::parse_service_config(nanomrac::config::to_yaml(cfg, cfg.run), "inf").run.change_time_s));
  // Nor does one at or after its end (a preset's 5 s in a shorter run): written as never,
  // so that the file reads back (a change_time given in [duration, inf) is refused).
  cfg.run.change_time_s = 5.0;
  EXPECT_TRUE(std::isinf(nanomrac::config::parse_service_config(nanomrac::config::to_yaml(cfg, cfg.run), "late").run.change_time_s));
}

TEST(Config, DdsSecurityNeedsADirectoryAndAnIdentity) {
  const auto err = [](const char* y) {
    try {
      (void)nanomrac::config::parse_service_config(y, "test");
      return std::string("accepted");
    } catch (const std::invalid_argument& e) {
      return std::string(e.what());
    }
  };
  EXPECT_NE(err("dds: {security: {dir: /x}}").find("give both dir and identity"), std::string::npos);
  EXPECT_NE(err("dds: {security: {dir: /x, identity: loop, cert: y}}").find("dds.security"), std::string::npos);
  EXPECT_NE(err("dds: {security: /x}").find("dds.security: expected a mapping {dir: ..., identity: ...}"), std::string::npos);
  // Not through a discovery server (Fast DDS 2.9: common/dds/dds.cpp refuses the pair from
  // the environment too).
  EXPECT_NE(err("dds: {security: {dir: /x, identity: loop}, discovery_servers: \"127.0.0.1:11811\"}")
                .find("cannot authenticate through a discovery server"),
            std::string::npos);
}

// Every field of common/config/fields.def, each moved off its default (ints + 1, doubles
// + 0.5, booleans flipped: all inside their ranges), crosses the YAML writer and loader and
// the DDS message with its value: a layer that drops or swaps a field fails here by name.
TEST(Config, EveryFieldOfTheTableTravelsThroughYamlAndDds) {
  nanomrac::config::ServiceConfig c;
  const nanomrac::config::ServiceConfig defaults;
  std::size_t keys = 0;
#define NANOMRAC_FIELD(sec, key, ref, unit, range, doc) ++keys;
#define NANOMRAC_FIELD_IN(sec, sub, key, ref, unit, range, doc) ++keys;
#include "config/fields.def"
  EXPECT_EQ(nanomrac::test::bump_every_field(c), keys - 1);  // all but dds.discovery_servers
  nanomrac::config::validate(c);  // the moved values are valid ones
  const std::string y = nanomrac::config::to_yaml(c, c.run);
  const auto from_yaml = nanomrac::config::parse_service_config(y, "to_yaml");
  const auto from_dds = nd::from_msg(nd::to_msg(c, 1), defaults);
  // Every key moves, comes back from the YAML; a wire key comes back from DDS, a local one
  // stays the base's there.
#define NANOMRAC_CHECK(name, ref, wire)                                                              \
  {                                                                                                  \
    const auto v = NANOMRAC_TEST_VALUE(c, ref);                                                      \
    EXPECT_FALSE(v == NANOMRAC_TEST_VALUE(defaults, ref)) << name;                                   \
    EXPECT_TRUE(NANOMRAC_TEST_VALUE(from_yaml, ref) == v) << name << "\n" << y;                      \
    if (wire) EXPECT_TRUE(NANOMRAC_TEST_VALUE(from_dds, ref) == v) << name;                          \
    else EXPECT_TRUE(NANOMRAC_TEST_VALUE(from_dds, ref) == NANOMRAC_TEST_VALUE(defaults, ref)) << name; \
  }
#include "support/every_key.def"
#undef NANOMRAC_CHECK
}

// Every run key moves and comes back from the YAML (all but the preset, which the YAML does
// not write: every key is written) and from DDS (a whole run, its name too).
TEST(Config, EveryRunKeyTravelsThroughYamlAndDds) {
  const nanomrac::loop::RunSpec defaults;
  nanomrac::loop::RunSpec run;
  std::size_t keys = 0;
#define NANOMRAC_RUN(key, ref, unit, range, doc) ++keys;
#include "config/run_fields.def"
  EXPECT_EQ(nanomrac::test::bump_every_run_key(run, false), keys);
  nanomrac::loop::validate(run);
  const nanomrac::config::ServiceConfig c;
  const std::string y = nanomrac::config::to_yaml(c, run);
  const auto from_yaml = nanomrac::config::parse_service_config(y, "to_yaml").run;
  const auto from_dds = nd::from_msg(nd::to_msg(run));
#define NANOMRAC_RUN(key, ref, unit, range, doc)                                                     \
  {                                                                                                  \
    const auto v = NANOMRAC_TEST_RUN_VALUE(run, ref);                                                \
    EXPECT_FALSE(v == NANOMRAC_TEST_RUN_VALUE(defaults, ref)) << #key;                               \
    if (std::string(#key) != "preset") { EXPECT_TRUE(NANOMRAC_TEST_RUN_VALUE(from_yaml, ref) == v) << #key << "\n" << y; } \
    EXPECT_TRUE(NANOMRAC_TEST_RUN_VALUE(from_dds, ref) == v) << #key;                                \
  }
#include "config/run_fields.def"
}

// The run's keys before they carried their unit still load (a recording's configuration.yaml
// of before), as the new; both names of one key at once are refused, naming both.
TEST(Config, TheRunsOldKeyNamesStillLoadAndBothAtOnceAreRefused) {
  const auto a = nanomrac::config::parse_service_config(
      "experiment: {name: stationary-2, duration: 2, amplitude: 4, fr: 25, change_time: 1}\n", "old.yaml");
  const auto b = nanomrac::config::parse_service_config(
      "experiment: {preset: stationary-2, duration_s: 2, amplitude_um: 4, fr_hz: 25, change_time_s: 1}\n", "new.yaml");
  EXPECT_EQ(nd::to_msg(a.run), nd::to_msg(b.run));
  EXPECT_EQ(a.run.name, "stationary-2");
  EXPECT_DOUBLE_EQ(a.run.fr_hz, 25.0);
  try {
    (void)nanomrac::config::parse_service_config("experiment: {duration: 2, duration_s: 3}\n", "both.yaml");
    FAIL();
  } catch (const std::invalid_argument& e) {
    EXPECT_NE(std::string(e.what()).find("experiment.duration and experiment.duration_s"), std::string::npos) << e.what();
  }
}

// The table's ranges are what config::validate refuses, with the key, value, unit and range.
TEST(Config, TheTablesRangesAreCheckedWithTheirMessage) {
  const auto err = [](const char* y) {
    try {
      nanomrac::config::validate(nanomrac::config::parse_service_config(y, "test"));
      return std::string("accepted");
    } catch (const std::invalid_argument& e) {
      return std::string(e.what());
    }
  };
  EXPECT_EQ(err("loop: {harmonics: 17}"), "loop.harmonics = 17 is out of range [0, 16]");
  EXPECT_EQ(err("loop: {harmonic_rate: 0}"), "loop.harmonic_rate = 0 1/s is out of range (0, 10000]");
  EXPECT_EQ(err("loop: {status_period_ms: 5}"), "loop.status_period_ms = 5 ms is out of range [10, 60000]");
  EXPECT_EQ(err("estimator: {theta_delay: 0}"), "estimator.theta_delay = 0 samples is out of range [1, 400000]");
  EXPECT_EQ(err("loop: {harmonic_rate: .nan}"), "loop.harmonic_rate = nan 1/s is out of range (0, 10000]");
  EXPECT_EQ(err("loop: {harmonics: 16, harmonic_rate: 10000, status_period_ms: 10}"), "accepted");
  EXPECT_EQ(err("loop: {guard: {max_errr_um: 1}}").rfind("loop.guard.max_errr_um: unknown key", 0), 0u);
  EXPECT_EQ(err("loop: {rt: {max_missed_fraction: 1.5}}"), "loop.rt.max_missed_fraction = 1.5 is out of range [0, 1]");
}

// A realtime loop waits for its DAQ every period: over the DDS DAQ (a round trip to
// mrac-plant per sample) a 25 us period cannot be kept, and the configuration — or a run
// that asks for the realtime clock — is refused naming the keys, the period and what to use.
TEST(Config, ARealtimeLoopOverTheDdsDaqIsRefusedWithTheReason) {
  namespace ncfg = nanomrac::config;
  const auto err = [](const std::function<void()>& f) {
    try {
      f();
      return std::string("accepted");
    } catch (const std::invalid_argument& e) {
      return std::string(e.what());
    }
  };
  const auto rt_dds = ncfg::parse_service_config("loop: {clock: realtime, daq: dds}", "test");
  const std::string m = err([&] { ncfg::validate(rt_dds); });
  EXPECT_EQ(m.rfind("loop.clock = realtime with loop.daq = dds", 0), 0u) << m;
  EXPECT_NE(m.find("a realtime period of 25 us (design.fs = 40000 Hz)"), std::string::npos) << m;
  EXPECT_NE(m.find("a period of at least 1000 us"), std::string::npos) << m;
  EXPECT_NE(m.find("loop.daq = twin"), std::string::npos) << m;
  EXPECT_EQ(err([] { ncfg::validate(ncfg::parse_service_config("loop: {clock: realtime, daq: twin}", "test")); }),
            "accepted");
  // A lockstep configuration over DDS is fine; a run of it with the realtime clock is not.
  const auto lockstep_dds = ncfg::parse_service_config("loop: {clock: lockstep, daq: dds}", "test");
  EXPECT_EQ(err([&] { ncfg::validate(lockstep_dds); }), "accepted");
  nanomrac::loop::RunSpec run = nanomrac::loop::preset("payload-step");
  run.clock = nanomrac::loop::Clock::kRealtime;
  const std::string r = err([&] { ncfg::validate_run(lockstep_dds, run); });
  EXPECT_EQ(r.rfind("the run's clock = realtime with loop.daq = dds", 0), 0u) << r;
  run.clock = nanomrac::loop::Clock::kLockstep;
  EXPECT_EQ(err([&] { ncfg::validate_run(lockstep_dds, run); }), "accepted");
}
