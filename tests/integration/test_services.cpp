// mrac-loop, mrac-estimator and mrac-plant as separate processes on loopback, a private
// DDS domain per test, bounded in time; the test process listens on the same topics.
#include <chrono>
#include <cmath>
#include <csignal>
#include <fstream>
#include <map>
#include <thread>
#include <unistd.h>

#include <gtest/gtest.h>
#include <nlohmann/json.hpp>

#include "config/service_config.hpp"
#include "dds/dds.hpp"
#include "idl/nanomracPubSubTypes.h"
#include "sim/experiment.hpp"
#include "support/process.hpp"

namespace msg = nanomrac::msg;
namespace nd = nanomrac::dds;
namespace nt = nanomrac::testing;
using namespace std::chrono_literals;

namespace {

struct Graph {
  int domain;
  std::string dir, config;
  std::vector<std::string> env;

  Graph(int offset, const std::string& yaml) : domain(150 + (static_cast<int>(::getpid()) * 7 + offset) % 80) {
    dir = ::testing::TempDir() + "nanomrac_it_" + std::to_string(::getpid()) + "_" + std::to_string(offset) + "/";
    std::system(("mkdir -p " + dir).c_str());
    config = dir + "config.yaml";
    std::ofstream(config) << yaml << "dds: {domain: " << domain << "}\n";
    env = {"NANOMRAC_DDS_PROFILES=" NANOMRAC_SOURCE_DIR "/deploy/dds/profiles.xml"};
  }
  std::unique_ptr<nt::Process> start(const char* name, std::vector<std::string> extra = {}) {
    std::vector<std::string> args{"--config", config};
    args.insert(args.end(), extra.begin(), extra.end());
    return std::make_unique<nt::Process>(std::string(NANOMRAC_BIN_DIR "/") + name, args, env,
                                         dir + name + ".log");
  }
  std::string log(const char* name) const { return nt::read_file(dir + name + ".log"); }
};

// mrac-plant and mrac-estimator, then (once they are up) mrac-loop --json.
struct Running {
  std::unique_ptr<nt::Process> plant, est, loop;
};
Running start_graph(Graph& g) {
  Running r;
  r.plant = g.start("mrac-plant");
  r.est = g.start("mrac-estimator");
  std::this_thread::sleep_for(500ms);
  r.loop = g.start("mrac-loop", {"--json"});
  return r;
}

nlohmann::json summary_of(const std::string& log) {
  const auto start = log.find('{');
  const auto end = log.rfind('}');
  if (start == std::string::npos || end == std::string::npos) return {};
  return nlohmann::json::parse(log.substr(start, end - start + 1), nullptr, false);
}

}  // namespace

TEST(Services, DistributedLockstepRunReproducesTheOfflineRun) {
  Graph g(1, "experiment: {name: payload-step, duration: 2, change_time: 1}\n"
             "estimator: {map_every: 40, theta_delay: 400}\n"
             "loop: {clock: lockstep, daq: dds}\n");
  nd::Participant part(g.domain, "test-listener");
  nd::Reader<msg::SampleBlock, msg::SampleBlockPubSubType> blocks(part, "nanomrac/samples", "samples_reader");
  nd::Reader<msg::Estimates, msg::EstimatesPubSubType> estimates(part, "nanomrac/estimates", "samples_reader");
  auto [plant, est, loop] = start_graph(g);

  std::map<std::uint64_t, double> y;                                  // k -> ADC sample
  std::map<std::uint64_t, std::array<double, 3>> theta;               // k -> estimate
  msg::SampleBlock b;
  msg::Estimates e;
  const auto deadline = std::chrono::steady_clock::now() + 120s;
  while (std::chrono::steady_clock::now() < deadline) {
    bool any = false;
    while (blocks.take(b)) {
      any = true;
      for (std::uint32_t i = 0; i < b.count(); ++i) y[b.first_k() + i] = b.y()[i];
    }
    while (estimates.take(e)) {
      any = true;
      theta[e.k()] = {e.b0(), e.a1(), e.a0()};
    }
    if (!loop->running() && !any) break;
    if (!any) std::this_thread::sleep_for(2ms);
  }
  ASSERT_EQ(loop->wait(10s), 0) << g.log("mrac-loop");
  est->signal(SIGTERM);
  plant->signal(SIGTERM);
  EXPECT_EQ(est->wait(10s), 0);
  EXPECT_EQ(plant->wait(10s), 0);

  // The offline run of the same YAML.
  nanomrac::config::ServiceConfig cfg = nanomrac::config::load_service_config(g.config);
  cfg.sim.record_every = 1;
  const nanomrac::sim::SimResult off = nanomrac::sim::run(cfg.sim);
  ASSERT_EQ(off.trace.y.size(), 80000u);
  ASSERT_EQ(y.size(), 80000u) << "sample blocks lost";
  double worst_y = 0.0;
  for (const auto& [k, v] : y) worst_y = std::max(worst_y, std::abs(v - off.trace.y[k]));
  EXPECT_LE(worst_y, 1e-9) << "max |y_distributed - y_offline| um";
  ASSERT_GE(theta.size(), 1990u);
  double worst_th = 0.0;
  for (const auto& [k, t] : theta) {
    worst_th = std::max(worst_th, std::abs(t[0] / off.trace.b0[k] - 1.0));
    worst_th = std::max(worst_th, std::abs(t[1] / off.trace.a1[k] - 1.0));
    worst_th = std::max(worst_th, std::abs(t[2] / off.trace.a0[k] - 1.0));
  }
  EXPECT_LE(worst_th, 1e-9) << "max relative theta_hat difference";
  std::printf("distributed vs offline: max |dy| = %.3g um, max rel dtheta = %.3g over %zu samples\n", worst_y,
              worst_th, y.size());
}

TEST(Services, EstimatorKilledTheLoopRunsOnAndResumesWithARestartedOne) {
  Graph g(2, "experiment: {name: payload-step, duration: 4, change_time: 10}\n"
             "loop: {clock: lockstep, daq: dds, estimator_timeout_ms: 300}\n");
  nd::Participant part(g.domain, "test-listener");
  nd::Reader<msg::SampleBlock, msg::SampleBlockPubSubType> blocks(part, "nanomrac/samples", "samples_reader");
  auto [plant, est, loop] = start_graph(g);
  msg::SampleBlock b;
  std::uint64_t k = 0, seq_before = 0, restart_k = 0;
  bool killed = false, restarted = false;
  std::unique_ptr<nt::Process> est2;
  const auto deadline = std::chrono::steady_clock::now() + 120s;
  while (loop->running() && std::chrono::steady_clock::now() < deadline) {
    if (!blocks.take(b, 20000us)) continue;
    k = b.first_k() + b.count();
    if (!killed && k > 40000) {
      seq_before = b.theta_sequence();
      est->signal(SIGKILL);
      killed = true;
    }
    if (killed && !restarted && k > 50000) {
      est2 = g.start("mrac-estimator");
      restarted = true;
      restart_k = k;
    }
  }
  ASSERT_EQ(loop->wait(20s), 0) << g.log("mrac-loop");
  const auto j = summary_of(g.log("mrac-loop"));
  ASSERT_FALSE(j.is_discarded()) << g.log("mrac-loop");
  EXPECT_EQ(j["samples"].get<std::uint64_t>(), 160000u);
  EXPECT_GE(j["theta_c"]["estimator_losses"].get<int>(), 1);
  EXPECT_GT(seq_before, 0u);
  // The restarted estimator joins after restart_k, warms up for 1 s (40 000 samples) and
  // then publishes: theta_c from after its warm-up must be in force at the end.
  ASSERT_TRUE(restarted);
  EXPECT_GT(j["theta_c"]["sequence_in_force"].get<std::uint64_t>(), (restart_k + 40000) / 40)
      << "the restarted estimator's theta_c did not reach the loop\n" << g.log("mrac-estimator");
  EXPECT_LT(j["tracking"]["rmse_rel"].get<double>(), 0.2);  // still tracking on the last good theta_c
}

TEST(Services, PlantKilledTheLoopFaultsWithinTheTimeoutAndDoesNotHang) {
  Graph g(3, "experiment: {name: stationary-1, duration: 30}\n"
             "loop: {clock: lockstep, daq: dds, daq_timeout_ms: 300}\n");
  nd::Participant part(g.domain, "test-listener");
  nd::Reader<msg::SampleBlock, msg::SampleBlockPubSubType> blocks(part, "nanomrac/samples", "samples_reader");
  auto [plant, est, loop] = start_graph(g);
  msg::SampleBlock b;
  while (loop->running()) {
    if (blocks.take(b, 20000us) && b.first_k() > 8000) break;
  }
  plant->signal(SIGKILL);
  const auto t0 = std::chrono::steady_clock::now();
  const auto rc = loop->wait(10s);
  const double took = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  ASSERT_TRUE(rc.has_value()) << "the loop hung after the plant died";
  EXPECT_EQ(*rc, 3) << g.log("mrac-loop");
  EXPECT_LT(took, 5.0);
  const auto j = summary_of(g.log("mrac-loop"));
  EXPECT_EQ(j["state"], "fault");
  EXPECT_NE(j["fault"].get<std::string>().find("DAQ timeout"), std::string::npos);
  EXPECT_NE(g.log("mrac-loop").find("DAC driven to 0 V"), std::string::npos);
  est->signal(SIGTERM);
}

TEST(Services, BadThetaCIsRefusedAndTheLoopIsUnaffected) {
  Graph g(4, "experiment: {name: stationary-1, duration: 1.5}\n"
             "loop: {clock: lockstep, daq: dds}\n");
  nd::Participant part(g.domain, "test-attacker");
  nd::Writer<msg::ControllerParams, msg::ControllerParamsPubSubType> bad(part, "nanomrac/theta_c", "theta_writer");
  auto [plant, est, loop] = start_graph(g);
  ASSERT_TRUE(bad.wait_matched(1, 10s));  // the loop's reader
  std::this_thread::sleep_for(300ms);
  msg::ControllerParams p;
  p.sequence_number(7);
  p.valid_from(0);
  p.theta1()[0] = NAN;  // non-finite
  p.c0(40000.0);
  p.b0_hat(2.33e6);
  p.a1_hat(131);
  p.a0_hat(21.9e6);
  ASSERT_TRUE(bad.write(p));
  msg::ControllerParams q = p;  // finite, but not a solution of eq. (7) for its estimate
  q.sequence_number(8);
  for (int i = 0; i < 6; ++i) q.theta1()[i] = q.theta2()[i] = 1.0;
  q.theta3(1.0);
  ASSERT_TRUE(bad.write(q));
  ASSERT_EQ(loop->wait(60s), 0) << g.log("mrac-loop");
  const auto j = summary_of(g.log("mrac-loop"));
  EXPECT_EQ(j["theta_c"]["refusals"].get<int>(), 2) << g.log("mrac-loop");
  EXPECT_LT(j["tracking"]["rmse_rel"].get<double>(), 0.1);
  est->signal(SIGTERM);
  plant->signal(SIGTERM);
}

TEST(Services, SigtermStopsTheLoopCleanlyAtASafeValue) {
  Graph g(5, "experiment: {name: stationary-1, duration: 30}\n"
             "loop: {clock: lockstep, daq: dds, safe_u: 0}\n");
  nd::Participant part(g.domain, "test-listener");
  nd::Reader<msg::SampleBlock, msg::SampleBlockPubSubType> blocks(part, "nanomrac/samples", "samples_reader");
  auto [plant, est, loop] = start_graph(g);
  msg::SampleBlock b;
  while (loop->running()) {
    if (blocks.take(b, 20000us) && b.first_k() > 4000) break;
  }
  loop->signal(SIGTERM);
  const auto rc = loop->wait(10s);
  ASSERT_TRUE(rc.has_value()) << "the loop did not stop";
  EXPECT_EQ(*rc, 0) << g.log("mrac-loop");
  const auto j = summary_of(g.log("mrac-loop"));
  EXPECT_EQ(j["state"], "stopped");
  EXPECT_LT(j["samples"].get<std::uint64_t>(), 1200000u);
  est->signal(SIGTERM);
  plant->signal(SIGTERM);
  EXPECT_EQ(est->wait(10s), 0);
  EXPECT_EQ(plant->wait(10s), 0);
}

TEST(Services, BadConfigurationIsNamedAndExitsTwo) {
  Graph g(6, "loop: {clock: sometimes}\n");
  for (const char* bin : {"mrac-loop", "mrac-estimator", "mrac-plant"}) {
    auto p = g.start(bin);
    EXPECT_EQ(p->wait(10s), 2) << bin;
    EXPECT_NE(g.log(bin).find("loop.clock"), std::string::npos) << g.log(bin);
  }
  Graph h(7, "estimator: {theta_delay: 10}\n");
  auto p = h.start("mrac-loop");
  EXPECT_EQ(p->wait(10s), 2);
  EXPECT_NE(h.log("mrac-loop").find("theta_delay"), std::string::npos) << h.log("mrac-loop");
}

TEST(Services, PlantTakesAPayloadCommandAtItsSample) {
  Graph g(8, "experiment: {name: stationary-1, duration: 1}\n"
             "loop: {clock: lockstep, daq: dds}\n");
  nd::Participant part(g.domain, "test-operator");
  nd::Writer<msg::Command, msg::CommandPubSubType> cmd(part, "nanomrac/command", "state_writer");
  nd::Reader<msg::PlantTruth, msg::PlantTruthPubSubType> truth(part, "nanomrac/plant/truth", "status_reader");
  msg::Command c;
  c.id(1);
  c.kind(msg::CMD_PAYLOAD_ON);
  c.at_k(20000);
  ASSERT_TRUE(cmd.write(c));  // transient-local: the plant gets it when it joins
  auto [plant, est, loop] = start_graph(g);
  msg::PlantTruth t;
  bool before_ok = true, after_seen = false, after_ok = true;
  while (loop->running()) {
    if (!truth.take(t, 20000us)) continue;
    if (t.k() < 20000) before_ok = before_ok && !t.payload() && t.b0() == 2.33e6;
    if (t.k() > 20000) {
      after_seen = true;
      after_ok = after_ok && t.payload() && t.b0() == 1.97e6 && t.a0() == 18.1e6;
    }
  }
  EXPECT_EQ(loop->wait(10s), 0) << g.log("mrac-loop");
  EXPECT_TRUE(before_ok);
  EXPECT_TRUE(after_seen);
  EXPECT_TRUE(after_ok);
  est->signal(SIGTERM);
  plant->signal(SIGTERM);
}

TEST(Services, EstimatorCountsGapsInTheSampleIndices) {
  Graph g(9, "experiment: {name: stationary-1, duration: 1}\n");
  nd::Participant part(g.domain, "test-loop");
  nd::Writer<msg::SampleBlock, msg::SampleBlockPubSubType> blocks(part, "nanomrac/samples", "samples_writer");
  nd::Reader<msg::Estimates, msg::EstimatesPubSubType> estimates(part, "nanomrac/estimates", "samples_reader");
  auto est = g.start("mrac-estimator");
  ASSERT_TRUE(blocks.wait_matched(1, 10s));
  std::this_thread::sleep_for(300ms);
  // Blocks 0, 1, 3, 4: block 2 (samples 400..599) is missing.
  for (std::uint64_t blk : {0u, 1u, 3u, 4u}) {
    msg::SampleBlock b;
    b.first_k(blk * 200);
    b.count(200);
    for (int i = 0; i < 200; ++i) {
      const double t = static_cast<double>(blk * 200 + i) / 40000.0;
      b.u()[i] = 2.0 * std::sin(2 * M_PI * 50 * t);
      b.y()[i] = 0.25 * std::sin(2 * M_PI * 50 * t - 0.2);
    }
    ASSERT_TRUE(blocks.write(b));
  }
  msg::Estimates e;
  std::uint64_t gaps = 0, last_k = 0;
  const auto end = std::chrono::steady_clock::now() + 10s;
  while (std::chrono::steady_clock::now() < end && last_k < 999) {
    if (!estimates.take(e, 20000us)) continue;
    gaps = e.gaps();
    last_k = e.k();
  }
  EXPECT_EQ(last_k, 999u);
  EXPECT_EQ(gaps, 1u);
  est->signal(SIGTERM);
  EXPECT_EQ(est->wait(10s), 0);
  EXPECT_NE(g.log("mrac-estimator").find("gap in the samples: expected 400, got 600"), std::string::npos)
      << g.log("mrac-estimator");
}

TEST(Services, EstimatorRefusesAConfigurationThatDiffersFromTheLoops) {
  Graph g(10, "experiment: {name: stationary-1, duration: 5}\nloop: {clock: lockstep, daq: dds}\n");
  Graph other(11, "estimator: {map_every: 20}\n");
  // The estimator gets a different schedule but the loop's domain.
  std::ofstream(other.config) << "estimator: {map_every: 20}\ndds: {domain: " << g.domain << "}\n";
  auto plant = g.start("mrac-plant");
  auto est = other.start("mrac-estimator");
  std::this_thread::sleep_for(300ms);
  auto loop = g.start("mrac-loop", {"--json"});
  EXPECT_EQ(est->wait(20s), 2) << other.log("mrac-estimator");
  EXPECT_NE(other.log("mrac-estimator").find("estimator.map_every: loop 40"), std::string::npos)
      << other.log("mrac-estimator");
  loop->signal(SIGTERM);
  plant->signal(SIGTERM);
}
