#include <cstdio>
#include <fstream>
#include <map>
#include <regex>
#include <sstream>
#include <string>
#include <sys/wait.h>
#include <unistd.h>

#include <gtest/gtest.h>
#include <nlohmann/json.hpp>

#include "support/run_command.hpp"

namespace {
using SimRun = nanomrac::testing::CommandResult;

SimRun run_sim(const std::string& args, bool merge_stderr = true) {
  return nanomrac::testing::run_command(std::string(MRAC_BIN) + " sim --no-progress " + args +
                                        (merge_stderr ? " 2>&1" : " 2>/dev/null"));
}
}  // namespace

TEST(MracSimCli, JsonHasTheDocumentedKeys) {
  const SimRun r = run_sim("--experiment payload-step --duration 6 --json", false);
  ASSERT_EQ(r.code, 0) << r.out;
  const auto j = nlohmann::json::parse(r.out);
  for (const char* k : {"b0", "a1", "a0"}) {
    EXPECT_TRUE(j["truth"]["before"][k].is_number()) << k;
    EXPECT_TRUE(j["truth"]["after"][k].is_number()) << k;
    EXPECT_TRUE(j["estimates"]["final"][k].is_number()) << k;
    EXPECT_TRUE(j["estimates"]["mean_last_second"][k].is_number()) << k;
    EXPECT_TRUE(j["convergence_s"].contains(k)) << k;
    EXPECT_TRUE(j["convergence_after_change_s"].contains(k)) << k;
  }
  for (const char* k : {"rmse_um", "rmse_rel", "max_err_um", "max_err_rel"}) EXPECT_TRUE(j["tracking"][k].is_number()) << k;
  EXPECT_TRUE(j["wall_s"].is_number());
  // Twin truth: b0 above Table I (large-signal gain), a0 as Table I.
  EXPECT_GT(j["truth"]["before"]["b0"].get<double>(), 2.33e6);
  EXPECT_DOUBLE_EQ(j["truth"]["before"]["a0"].get<double>(), 21.9e6);
}

TEST(MracSimCli, StationaryHasNoChange) {
  const SimRun r = run_sim("--experiment stationary-2 --duration 1.5 --plant ideal --json", false);
  ASSERT_EQ(r.code, 0) << r.out;
  const auto j = nlohmann::json::parse(r.out);
  EXPECT_TRUE(j["truth"]["after"].is_null());
  EXPECT_TRUE(j["convergence_after_change_s"].is_null());
  EXPECT_DOUBLE_EQ(j["truth"]["before"]["b0"].get<double>(), 1.97e6);
}

TEST(MracSimCli, CsvAndPlots) {
  const std::string base = testing::TempDir() + "mrac_sim_" + std::to_string(::getpid());
  const SimRun r = run_sim("--duration 0.5 --plant ideal --csv " + base + ".csv --plot " + base);
  ASSERT_EQ(r.code, 0) << r.out;
  std::ifstream f(base + ".csv");
  std::string header, line;
  std::getline(f, header);
  EXPECT_EQ(header, "t_s,r_um,y_m_um,y_true_um,y_um,u_dac_v,b0_hat,a1_hat,a0_hat");
  int rows = 0;
  while (std::getline(f, line)) ++rows;
  EXPECT_EQ(rows, 20000);  // every sample of 0.5 s at 40 kHz
  for (const char* png : {"_estimates.png", "_response.png"}) {
    std::ifstream p(base + png, std::ios::binary);
    char sig[4] = {};
    p.read(sig, 4);
    EXPECT_EQ(std::string(sig + 1, 3), "PNG") << png;
    std::remove((base + png).c_str());
  }
  std::remove((base + ".csv").c_str());
}

TEST(MracSimCli, DivergenceExitsThreeWithoutNumbers) {
  const SimRun r = run_sim("--duration 1 --gamma 5e9,5e4,5e10 --json", false);
  EXPECT_EQ(r.code, 3) << r.out;
  const auto j = nlohmann::json::parse(r.out);
  EXPECT_TRUE(j["diverged"].get<bool>());
  EXPECT_FALSE(j.contains("tracking"));
  EXPECT_FALSE(j.contains("estimates"));
}

TEST(MracSimCli, BadOptionsNameTheValue) {
  struct Case {
    std::string args, needle;
  };
  for (const Case& c : {Case{"--experiment fig12", "fig12"}, Case{"--plant real", "real"},
                        Case{"--law kalman", "kalman"}, Case{"--prefilter fancy", "fancy"},
                        Case{"--duration -1", "duration"}, Case{"--initial-estimate-scale 0", "initial_estimate_scale = 0"},
                        Case{"--gamma 1,2", "--gamma"}, Case{"--map-every 0", "map_every"},
                        Case{"--kappa -2", "kappa"}, Case{"--w1 900:475", "W1"}, Case{"--dead-zone -1", "dead_zone = -1"},
                        Case{"--seed abc", "seed"}}) {
    const SimRun r = run_sim(c.args);
    EXPECT_EQ(r.code, 2) << c.args << ": " << r.out;
    EXPECT_NE(r.out.find(c.needle), std::string::npos) << c.args << ": " << r.out;
  }
}

// --json reports the configuration in effect (the file's, with the flags over it), not
// the flags' defaults.
TEST(MracSimCli, JsonReportsTheEffectiveConfiguration) {
  const std::string path = ::testing::TempDir() + "mrac_sim_effective.yaml";
  std::ofstream(path) << "experiment: {name: stationary-1, duration: 0.2, adapt: false}\n"
                         "estimator: {law: least-squares, map_every: 20, theta_delay: 400}\n"
                         "twin: {mode: ideal, seed: 3}\n";
  const SimRun r = run_sim("--config " + path + " --json", false);
  ASSERT_EQ(r.code, 0) << r.out;
  const auto j = nlohmann::json::parse(r.out);
  EXPECT_EQ(j["experiment"]["law"], "least-squares");
  EXPECT_EQ(j["experiment"]["map_every"], 20);
  EXPECT_EQ(j["experiment"]["theta_delay"], 400);
  EXPECT_EQ(j["experiment"]["plant"], "ideal");
  EXPECT_EQ(j["experiment"]["seed"], 3);
  EXPECT_EQ(j["experiment"]["adapt"], false);
  EXPECT_EQ(j["experiment"]["name"], "stationary-1");
}

// The truth mrac sim prints is the twin's effective one (b0 with the hysteresis gain at
// the run's amplitude), and it says so, so that it is not taken for Table I's nominal
// values that `mrac report` shows (test_mrac_units.cpp).
TEST(MracSimCli, TruthIsLabelledAsTheTwinsEffectiveParameters) {
  const SimRun r = run_sim("--duration 1 --change-time 0.5", false);
  ASSERT_EQ(r.code, 0) << r.out;
  EXPECT_NE(r.out.find("effective truth, before"), std::string::npos) << r.out;
  EXPECT_NE(r.out.find("effective truth, after"), std::string::npos) << r.out;
  EXPECT_NE(r.out.find("hysteresis describing gain"), std::string::npos) << r.out;
  EXPECT_NE(r.out.find("not Table I's nominal"), std::string::npos) << r.out;
  const SimRun ideal = run_sim("--duration 0.5 --plant ideal", false);
  ASSERT_EQ(ideal.code, 0) << ideal.out;
  EXPECT_NE(ideal.out.find("Table I truth, before"), std::string::npos) << ideal.out;
}

TEST(MracSimCli, NegativeSeedIsRefusedWithItsRange) {
  for (const char* seed : {"-1", "-7", "18446744073709551616"}) {
    const SimRun r = run_sim(std::string("--duration 0.1 --seed ") + seed);
    EXPECT_EQ(r.code, 2) << seed << ": " << r.out;
    EXPECT_NE(r.out.find(std::string("--seed = '") + seed + "'"), std::string::npos) << r.out;
    EXPECT_NE(r.out.find("[0, 18446744073709551615]"), std::string::npos) << r.out;
  }
  const SimRun big = run_sim("--duration 0.1 --plant ideal --seed 18446744073709551615 --json", false);
  ASSERT_EQ(big.code, 0) << big.out;
  EXPECT_EQ(nlohmann::json::parse(big.out)["experiment"]["seed"].get<unsigned long long>(), 18446744073709551615ull);
}

// A payload change asked for at or after the run's end would silently never happen.
TEST(MracSimCli, ChangeTimeAtOrBeyondTheRunIsRefused) {
  for (const char* t : {"20", "10"}) {
    const SimRun r = run_sim(std::string("--duration 10 --change-time ") + t);
    EXPECT_EQ(r.code, 2) << t << ": " << r.out;
    EXPECT_NE(r.out.find(std::string("change_time_s = ") + t + " s is out of range [0, 10)"), std::string::npos) << r.out;
    EXPECT_NE(r.out.find("experiment.duration_s = 10 s"), std::string::npos) << r.out;
  }
  // The preset's change at 5 s in a shorter run was not asked for: the run has no change.
  const SimRun shorter = run_sim("--duration 0.2 --plant ideal --json", false);
  ASSERT_EQ(shorter.code, 0) << shorter.out;
  EXPECT_TRUE(nlohmann::json::parse(shorter.out)["experiment"]["change_time_s"].is_null());
  // ... and the text says so, for a preset and for a configuration file alike.
  for (const std::string args : {"--duration 0.2 --plant ideal",
                                 "--config " NANOMRAC_SOURCE_DIR "/deploy/configs/payload_step.yaml --duration 0.2"}) {
    const SimRun text = run_sim(args, false);
    ASSERT_EQ(text.code, 0) << text.out;
    EXPECT_NE(text.out.find("payload change: none (the experiment's at 5 s is at or after the run's end, 0.2 s)"),
              std::string::npos)
        << args << ": " << text.out;
  }
  const SimRun inside = run_sim("--duration 0.2 --change-time 0.1 --plant ideal --json", false);
  ASSERT_EQ(inside.code, 0) << inside.out;
  EXPECT_DOUBLE_EQ(nlohmann::json::parse(inside.out)["experiment"]["change_time_s"].get<double>(), 0.1);
}

// replay takes every estimator setting from the recording unless a flag is given, so its
// help must not show mrac sim's defaults (CLI11 prints them as "--kappa FLOAT=2").
TEST(MracReplayCli, HelpShowsNoDefaultsForTheRecordedSettings) {
  // Each option's entry: its line and the description lines under it.
  auto entries = [](const std::string& help) {
    std::map<std::string, std::string> e;
    std::istringstream lines(help);
    std::string line, current;
    while (std::getline(lines, line)) {
      const auto first = line.find_first_not_of(' ');
      if (first == std::string::npos) continue;
      if (line.compare(first, 2, "--") == 0) current = line.substr(first, line.find_first_of(" =", first) - first);
      if (!current.empty()) e[current] += line + "\n";
    }
    return e;
  };
  const SimRun r = nanomrac::testing::run_command(std::string(MRAC_BIN) + " replay --help 2>&1");
  ASSERT_EQ(r.code, 0) << r.out;
  const auto replay = entries(r.out);
  const SimRun s = nanomrac::testing::run_command(std::string(MRAC_BIN) + " sim --help 2>&1");
  const auto sim = entries(s.out);
  for (const char* flag : {"--initial-estimate-scale", "--prefilter", "--law", "--map-every", "--kappa", "--alpha0",
                           "--gamma", "--projection", "--dead-zone", "--k2", "--w1", "--theta-delay"}) {
    ASSERT_TRUE(replay.count(flag)) << flag << "\n" << r.out;
    const std::string& e = replay.at(flag);
    EXPECT_NE(e.find("default: the recorded value"), std::string::npos) << e;
    EXPECT_FALSE(std::regex_search(e, std::regex(std::string("^ *") + flag + " [A-Z]+="))) << "a default shown: " << e;
  }
  // mrac sim keeps showing its own.
  ASSERT_TRUE(sim.count("--kappa")) << s.out;
  EXPECT_NE(sim.at("--kappa").find("--kappa FLOAT=2"), std::string::npos) << sim.at("--kappa");
  EXPECT_NE(sim.at("--law").find("--law TEXT=integral"), std::string::npos) << sim.at("--law");
}
