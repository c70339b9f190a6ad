#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <fstream>
#include <sstream>
#include <string>
#include <sys/wait.h>

#include <gtest/gtest.h>
#include <nlohmann/json.hpp>

#include "support/run_command.hpp"

namespace {

using CliRun = nanomrac::testing::CommandResult;

CliRun run_mrac(const std::string& args) {
  return nanomrac::testing::run_command(std::string(MRAC_BIN) + " " + args + " 2>&1");
}

std::string temp_path(const std::string& suffix) {
  return testing::TempDir() + "mrac_cli_" + std::to_string(::getpid()) + suffix;
}

}  // namespace

TEST(MracDesignCli, JsonHasTheDocumentedKeys) {
  const CliRun r = run_mrac("design --json");
  ASSERT_EQ(r.code, 0) << r.out;
  const auto j = nlohmann::json::parse(r.out);
  ASSERT_EQ(j["theta1"].size(), 6u);
  ASSERT_EQ(j["theta2"].size(), 6u);
  EXPECT_TRUE(j["theta3"].is_number());
  EXPECT_TRUE(j["c0"].is_number());
  EXPECT_GT(j["sensitivity"]["bandwidth_hz"].get<double>(), 80.0);
  EXPECT_LT(j["sensitivity"]["bandwidth_hz"].get<double>(), 100.0);
  EXPECT_GT(j["sensitivity"]["peak"].get<double>(), 1.0);
  EXPECT_TRUE(j["sensitivity"]["peak_hz"].is_number());
  EXPECT_NEAR(j["complementary"]["bandwidth_hz"].get<double>(), 900.0, 1e-3);
  EXPECT_LT(j["complementary"]["max_relative_deviation_from_wm"].get<double>(), 1e-9);
  EXPECT_EQ(j["closed_loop_poles"].size(), 19u);
  for (const auto& p : j["closed_loop_poles"]) EXPECT_LT(p[0].get<double>(), 0.0);
  EXPECT_TRUE(j["stable"].get<bool>());
  EXPECT_TRUE(j["robustness"]["margin"].is_number());
  EXPECT_TRUE(j["robustness"]["satisfied"].get<bool>());
  // c0 = km / kp with km = wm^7, kp = b0 wc^4 (eq. 6), default b0 = 1.97e6.
  const double w = 2 * M_PI;
  EXPECT_NEAR(j["c0"].get<double>(), std::pow(w * 900, 7) / (1.97e6 * std::pow(w * 1100, 4)), 1e-9 * j["c0"].get<double>());
}

TEST(MracDesignCli, FlagsChangeTheDesign) {
  const auto a = nlohmann::json::parse(run_mrac("design --json").out);
  const auto b = nlohmann::json::parse(run_mrac("design --json --b0 2.33e6 --a1 131 --a0 21.9e6").out);
  EXPECT_NE(a["c0"].get<double>(), b["c0"].get<double>());
  EXPECT_DOUBLE_EQ(b["plant"]["b0"].get<double>(), 2.33e6);
}

TEST(MracDesignCli, ConfigFileAndFlagPrecedence) {
  const std::string cfg = temp_path(".yaml");
  std::ofstream(cfg) << "plant: {b0: 2.33e6, a1: 131, a0: 21.9e6}\ndesign: {fm: 800}\n";
  const auto j = nlohmann::json::parse(run_mrac("design --json --config " + cfg + " --fl 700").out);
  EXPECT_DOUBLE_EQ(j["plant"]["a0"].get<double>(), 21.9e6);
  EXPECT_DOUBLE_EQ(j["design"]["fm_hz"].get<double>(), 800.0);
  EXPECT_DOUBLE_EQ(j["design"]["fl_hz"].get<double>(), 700.0);
  std::ofstream(cfg) << "plant: {b0: 2.33e6, damping: 3}\n";
  const CliRun bad = run_mrac("design --config " + cfg);
  EXPECT_EQ(bad.code, 2);
  EXPECT_NE(bad.out.find("plant.damping"), std::string::npos) << bad.out;
  std::remove(cfg.c_str());
  const CliRun missing = run_mrac("design --config /nonexistent/x.yaml");
  EXPECT_EQ(missing.code, 2);
  EXPECT_NE(missing.out.find("/nonexistent/x.yaml"), std::string::npos) << missing.out;
}

TEST(MracDesignCli, BadValuesNameTheValueAndExitTwo) {
  struct Case {
    std::string args, needle;
  };
  for (const Case& c : {Case{"--b0 -1", "b0 = -1"}, Case{"--a1 0", "a1 = 0"}, Case{"--a0 nan", "a0 = nan"},
                        Case{"--fc 25000", "fc = 25000"}, Case{"--fm 0", "fm = 0"}, Case{"--fl inf", "fl = inf"},
                        Case{"--fs -40000", "fs = -40000"}, Case{"--gain-decrease 1.5", "gain decrease"},
                        Case{"--b0 abc", "b0"}}) {
    const CliRun r = run_mrac("design " + c.args);
    EXPECT_EQ(r.code, 2) << c.args << ": " << r.out;
    EXPECT_NE(r.out.find(c.needle), std::string::npos) << c.args << ": " << r.out;
  }
  const CliRun nyq = run_mrac("design --fc 25000");
  EXPECT_NE(nyq.out.find("Nyquist"), std::string::npos) << nyq.out;
}

TEST(MracDesignCli, BodeCsvAndPlot) {
  const std::string csv = temp_path(".csv"), png = temp_path(".png");
  const CliRun r = run_mrac("design --bode " + csv + " --plot " + png);
  ASSERT_EQ(r.code, 0) << r.out;
  std::ifstream f(csv);
  std::string header, line;
  std::getline(f, header);
  EXPECT_EQ(header, "f_hz,T_mag,T_mag_db,T_phase_deg,S_mag,S_mag_db,S_phase_deg,Wm_mag,Wm_mag_db,Wm_phase_deg");
  int rows = 0;
  double max_dev = 0.0;
  while (std::getline(f, line)) {
    std::stringstream ss(line);
    std::string cell;
    std::vector<double> v;
    while (std::getline(ss, cell, ',')) v.push_back(std::stod(cell));
    ASSERT_EQ(v.size(), 10u);
    if (v[0] >= 1.0) max_dev = std::max(max_dev, std::abs(v[1] - v[7]) / v[7]);
    ++rows;
  }
  EXPECT_GT(rows, 1000);
  EXPECT_LT(max_dev, 1e-8);  // |T| = |Wm| in the file too
  std::ifstream p(png, std::ios::binary);
  char sig[8] = {};
  p.read(sig, 8);
  EXPECT_EQ(std::string(sig + 1, 3), "PNG");
  std::remove(csv.c_str());
  std::remove(png.c_str());
}

TEST(MracDesignCli, GridSearchOnASmallGrid) {
  const CliRun r = run_mrac("design --grid --json --grid-fm 800:1000:100 --grid-fc 1000:1200:100");
  ASSERT_EQ(r.code, 0) << r.out;
  const auto j = nlohmann::json::parse(r.out);
  EXPECT_EQ(j["evaluated"].get<int>(), 9);
  ASSERT_FALSE(j["choice"].is_null());
  EXPECT_DOUBLE_EQ(j["choice"]["fm_hz"].get<double>(), 900.0);
  EXPECT_DOUBLE_EQ(j["choice"]["fc_hz"].get<double>(), 1100.0);
  const CliRun bad = run_mrac("design --grid --grid-fm 800-1000");
  EXPECT_EQ(bad.code, 2);
  EXPECT_NE(bad.out.find("--grid-fm"), std::string::npos) << bad.out;
}

TEST(MracDesignCli, HelpAndUsage) {
  EXPECT_EQ(run_mrac("design --help").code, 0);
  EXPECT_EQ(run_mrac("").code, 2);
  EXPECT_EQ(run_mrac("design --no-such-flag").code, 2);
}
