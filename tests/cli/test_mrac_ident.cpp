// mrac ident (issue 24): the stage measured on the twin offline, the fit beside the truth, the
// files, `mrac design --from` on them, the sweep of Fig. 4, and bad values named.
#include <cmath>
#include <fstream>
#include <string>
#include <unistd.h>

#include <gtest/gtest.h>
#include <nlohmann/json.hpp>

#include "support/run_command.hpp"

namespace {
using IdentRun = nanomrac::testing::CommandResult;

IdentRun mrac(const std::string& args, bool merge_stderr = true) {
  return nanomrac::testing::run_command(std::string(MRAC_BIN) + " " + args + (merge_stderr ? " 2>&1" : " 2>/dev/null"));
}
std::string temp_dir(const char* name) { return testing::TempDir() + name + std::to_string(::getpid()); }
}  // namespace

TEST(MracIdentCli, MeasuresTheTwinAndWritesAPlantThatMracDesignTakes) {
  const std::string dir = temp_dir("mrac_ident_");
  const IdentRun r = mrac("ident --no-progress --json --out " + dir, false);
  ASSERT_EQ(r.code, 0) << r.out;
  const auto j = nlohmann::json::parse(r.out);
  // The twin's stage is Table I case 2 (no payload): recovered within 2 % (b0, a0) and 0.5 % (f0).
  EXPECT_DOUBLE_EQ(j["truth"]["b0"].get<double>(), 2.33e6);
  EXPECT_LT(std::abs(j["error_pct"]["b0"].get<double>()), 2.0);
  EXPECT_LT(std::abs(j["error_pct"]["a0"].get<double>()), 2.0);
  EXPECT_LT(std::abs(j["error_pct"]["f0_hz"].get<double>()), 0.5);
  EXPECT_GT(j["fit"]["b0"]["sigma"].get<double>(), 0.0);
  EXPECT_LT(j["against_twin_model"]["max_db"].get<double>(), 1.0);
  EXPECT_LT(j["against_twin_model"]["max_deg"].get<double>(), 5.0);
  for (const char* f : {"/response.csv", "/model.csv", "/ident.json", "/plant.yaml", "/response.png"})
    EXPECT_TRUE(std::ifstream(dir + f).good()) << f;
  std::ifstream csv(dir + "/response.csv");
  std::string header;
  std::getline(csv, header);
  EXPECT_EQ(header, "f_hz,mag_db,phase_deg,coherence,re_um_per_v,im_um_per_v,fit_mag_db,fit_phase_deg,twin_mag_db,twin_phase_deg");
  // One command from the measurement to the design: the fitted b0 is the design's.
  for (const char* from : {"/plant.yaml", "/ident.json"}) {
    const IdentRun d = mrac("design --json --from " + dir + from, false);
    ASSERT_EQ(d.code, 0) << from << ": " << d.out;
    const auto dj = nlohmann::json::parse(d.out);
    EXPECT_NEAR(dj["plant"]["b0"].get<double>() / j["fit"]["b0"]["value"].get<double>(), 1.0, 1e-6) << from << ": " << d.out.substr(0, 400);
  }
  EXPECT_NE(mrac("design --from " + dir + "/response.csv").code, 0) << "not an ident result";
}

TEST(MracIdentCli, ClosedLoopAndThePayload) {
  const IdentRun r = mrac("ident --no-progress --json --closed-loop --payload --periods 12", false);
  ASSERT_EQ(r.code, 0) << r.out;
  const auto j = nlohmann::json::parse(r.out);
  EXPECT_DOUBLE_EQ(j["truth"]["b0"].get<double>(), 1.97e6);
  EXPECT_LT(std::abs(j["error_pct"]["b0"].get<double>()), 2.0);
  EXPECT_LT(std::abs(j["error_pct"]["f0_hz"].get<double>()), 0.5);
}

TEST(MracIdentCli, TheSweepIsFig4) {
  const std::string cfg = temp_dir("mrac_ident_sweep_") + ".yaml";
  std::ofstream(cfg) << "twin: {sensor_gain: 0.4}\n";
  const IdentRun r = mrac("ident --json --config " + cfg + " --sweep 0.1,1,10,100", false);
  ASSERT_EQ(r.code, 0) << r.out;
  const auto j = nlohmann::json::parse(r.out);
  ASSERT_EQ(j["points"].size(), 4u);
  EXPECT_GT(j["points"][3]["relative_change"].get<double>(), 0.9) << "over 90 % at 100 V (the paper)";
  // The default sensor (+-10 um) clips at 100 V: said, not measured wrong.
  const IdentRun c = mrac("ident --sweep 0.1,100");
  EXPECT_EQ(c.code, 1) << c.out;
  EXPECT_NE(c.out.find("the ADC clipped"), std::string::npos) << c.out;
}

TEST(MracIdentCli, BadValuesAreNamed) {
  struct Case {
    const char* args;
    const char* says;
  } cases[] = {
      {"--excitation pink", "excitation 'pink'"},
      {"--f-hi 30000", "f_hi_hz = 30000 Hz"},
      {"--amplitude -1", "--amplitude = -1"},
      {"--periods 0", "excitation_periods = 0"},
      {"--sweep 1", "at least two amplitudes"},
      {"--sweep 10,1", "must ascend"},
      {"--modes 9", "--modes = 9"},
      {"--offset 600", "DAC saturated for"},
  };
  for (const auto& c : cases) {
    const IdentRun r = mrac(std::string("ident --no-progress ") + c.args);
    EXPECT_NE(r.code, 0) << c.args;
    EXPECT_NE(r.out.find(c.says), std::string::npos) << c.args << ": " << r.out;
  }
}
