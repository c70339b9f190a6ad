#include <algorithm>
#include <array>
#include <cmath>
#include <complex>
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

namespace {
// The stages the Table I payload change (case 1 -> case 2) makes of a stage that is not a
// Table I case: the same relative change of b0, a1, a0, either way.
std::vector<std::array<double, 3>> scaled_payload_change(double b0, double a1, double a0) {
  const double rb = 2.33e6 / 1.97e6, ra1 = 131.0 / 127.0, ra0 = 21.9e6 / 18.1e6;
  return {{b0 * rb, a1 * ra1, a0 * ra0}, {b0 / rb, a1 / ra1, a0 / ra0}};
}
}  // namespace

// The payload change in delta_m is relative to the stage designed for: for a stage that
// is not a Table I case, the Table I change scaled to it (docs/design.md). The margin is
// recomputed here from the design's own Bode data: |F Wm| = |(1 - S) Wm / T| (F T = 1 - S)
// times |delta_m| = max over the stage, the two scaled stages and g in {1, 1.9} of
// |g Gm_c / Gm - 1|.
TEST(MracDesignCli, PayloadChangeIsScaledToTheGivenStage) {
  const double b0 = 1.2e6, a1 = 300, a0 = 9e6;
  const std::string plant = " --b0 1.2e6 --a1 300 --a0 9e6";
  const std::string csv = temp_path("_payload.csv");
  const CliRun r = run_mrac("design --json --bode " + csv + plant);
  ASSERT_EQ(r.code, 0) << r.out;
  const auto w = nlohmann::json::parse(r.out)["robustness"]["with_payload_change"];
  const auto want = scaled_payload_change(b0, a1, a0);
  ASSERT_EQ(w["stages"].size(), want.size()) << w.dump();
  for (std::size_t i = 0; i < want.size(); ++i) {
    EXPECT_NEAR(w["stages"][i]["b0"].get<double>(), want[i][0], 1e-9 * want[i][0]);
    EXPECT_NEAR(w["stages"][i]["a1"].get<double>(), want[i][1], 1e-9 * want[i][1]);
    EXPECT_NEAR(w["stages"][i]["a0"].get<double>(), want[i][2], 1e-9 * want[i][2]);
  }
  using C = std::complex<double>;
  auto gm = [](double b, double c1, double c0, double f) {
    const C s(0.0, 2 * M_PI * f);
    return b / (s * s + c1 * s + c0);
  };
  std::ifstream f(csv);
  std::string line;
  std::getline(f, line);
  double margin = 0.0;
  while (std::getline(f, line)) {
    std::stringstream ss(line);
    std::string cell;
    std::vector<double> v;
    while (std::getline(ss, cell, ',')) v.push_back(std::stod(cell));
    ASSERT_EQ(v.size(), 10u);
    const C S = std::polar(v[4], v[6] * M_PI / 180.0);
    const double fwm = std::abs(1.0 - S) * v[7] / v[1];
    double delta = 0.0;
    for (const auto& c : want)
      for (double g : {1.0, 1.9}) delta = std::max(delta, std::abs(g * gm(c[0], c[1], c[2], v[0]) / gm(b0, a1, a0, v[0]) - 1.0));
    delta = std::max(delta, 0.9);  // the stage itself at g = 1.9
    margin = std::max(margin, fwm * delta);
  }
  std::remove(csv.c_str());
  EXPECT_NEAR(w["margin"].get<double>(), margin, 0.02 * margin);
  const CliRun text = run_mrac("design" + plant);
  EXPECT_NE(text.out.find("Table I payload change scaled to this stage"), std::string::npos) << text.out;
  // A Table I case: the other case, as in the paper.
  const auto t = nlohmann::json::parse(run_mrac("design --json").out)["robustness"]["with_payload_change"];
  ASSERT_EQ(t["stages"].size(), 1u) << t.dump();
  EXPECT_DOUBLE_EQ(t["stages"][0]["b0"].get<double>(), 2.33e6);
  EXPECT_DOUBLE_EQ(t["stages"][0]["a0"].get<double>(), 21.9e6);
}

// With plant flags the grid search designs for that stage: every triple it keeps has the
// eq. (10) margin of `mrac design` for that stage and triple.
TEST(MracDesignCli, GridSearchUsesTheGivenStage) {
  const std::string plant = " --b0 1.2e6 --a1 300 --a0 9e6";
  const CliRun r = run_mrac("design --grid --json --grid-fm 500:900:200 --grid-fc 700:1500:400" + plant);
  ASSERT_EQ(r.code, 0) << r.out;
  const auto j = nlohmann::json::parse(r.out);
  ASSERT_EQ(j["nominals"].size(), 1u) << j.dump();
  EXPECT_DOUBLE_EQ(j["nominals"][0]["b0"].get<double>(), 1.2e6);
  EXPECT_DOUBLE_EQ(j["nominals"][0]["a1"].get<double>(), 300.0);
  EXPECT_DOUBLE_EQ(j["nominals"][0]["a0"].get<double>(), 9e6);
  ASSERT_FALSE(j["feasible_per_pair"].empty()) << j.dump();
  for (const auto& c : j["feasible_per_pair"]) {
    std::ostringstream args;
    args << "design --json" << plant << " --fm " << c["fm_hz"].get<double>() << " --fl " << c["fl_hz"].get<double>()
         << " --fc " << c["fc_hz"].get<double>();
    const auto d = nlohmann::json::parse(run_mrac(args.str()).out);
    EXPECT_NEAR(c["margin"].get<double>(), d["robustness"]["margin"].get<double>(),
                1e-3 * d["robustness"]["margin"].get<double>())
        << args.str();
  }
  const CliRun text = run_mrac("design --grid --grid-fm 500:900:200 --grid-fc 700:1500:400" + plant);
  EXPECT_NE(text.out.find("for the given stage"), std::string::npos) << text.out;
  EXPECT_EQ(text.out.find("Table II"), std::string::npos) << text.out;
}
