// Input validation over the real binaries: each row an input, the exit code expected and
// the words the message must contain (the key and its range). The same ranges hold for
// the CLI, the YAML of every service and (through the same validate functions) the
// configure and start-run commands.
#include <cstdio>
#include <fstream>
#include <sstream>
#include <string>
#include <unistd.h>

#include <gtest/gtest.h>
#include <nlohmann/json.hpp>

#include "support/run_command.hpp"

namespace {
struct Row {
  std::string command;  // after the binary's path
  const char* binary;   // mrac, mrac-loop, mrac-estimator, mrac-plant
  int code;
  std::string words;
};

std::string yaml(const std::string& name, const std::string& text) {
  const std::string path = ::testing::TempDir() + "nanomrac_validation_" + std::to_string(::getpid()) + "_" + name;
  std::ofstream(path) << text;
  return path;
}
}  // namespace

TEST(Validation, EveryBadInputIsNamedWithItsRangeAndExitsTwo) {
  const std::string dir = ::testing::TempDir() + "nanomrac_validation_dir_" + std::to_string(::getpid());
  std::system(("mkdir -p " + dir).c_str());
  const std::vector<Row> rows = {
      {"sim --no-progress --duration 0.00001", "mrac", 2, "shorter than one sample"},
      {"sim --no-progress --kappa 1e308", "mrac", 2, "estimator.kappa = 1e+308 is out of range (0, 1000]"},
      {"sim --no-progress --amplitude 1e308", "mrac", 2, "experiment.amplitude_um = 1e+308 um is out of range (0, 100]"},
      {"sim --no-progress --gamma 5e6,5e1,1e20", "mrac", 2, "estimator.gamma[2] = 1e+20 is out of range"},
      {"sim --no-progress --config " + dir, "mrac", 2, "is a directory"},
      {"sim --no-progress --config " + yaml("fs.yaml", "design: {fs: 2e9}\n"), "mrac", 2, "fs = 2e+09 Hz is out of range [1000, 1e6]"},
      {"sim --no-progress --config " + yaml("long.yaml", "design: {fc: " + std::string(300, '9') + "x}\n"), "mrac", 2,
       "has the wrong type"},
      {"ctl --domain -5 status", "mrac", 2, "--domain -5 is out of range [0, 232]"},
      {"design --fc ''", "mrac", 2, "--fc: empty value"},
      {"design --b0 1e15", "mrac", 2, "b0 = 1e+15 um/(s^2 V) is out of range (0, 1e+12]"},
      {"design --grid --grid-fm 300:1500:0.001", "mrac", 2, "grid axis fm: 1.2e+06 points is out of range [1, 10000]"},
      {"sim --no-progress --config " + yaml("twice.yaml", "design: {fc: 1000, fc: 1200}\n"), "mrac", 2,
       "design.fc: given twice (ambiguous)"},
      {"--domain ''", "mrac-plant", 2, "--domain: empty value"},
      {"--domain -5", "mrac-loop", 2, "--domain -5 is out of range [0, 232]"},
      {"--bogus", "mrac-estimator", 2, "--bogus"},
      {"--config " + dir, "mrac-plant", 2, "is a directory"},
      {"--config " + yaml("safe.yaml", "loop: {safe_u: 1e300}\n"), "mrac-loop", 2, "loop.safe_u = 1e+300 V is out of the DAC range"},
      {"--config " + yaml("guard.yaml", "loop: {guard: {max_error_um: -1}}\n"), "mrac-loop", 2,
       "loop.guard.max_error_um = -1 um is out of range"},
      {"--config " + yaml("guardkey.yaml", "loop: {guard: {max_eror_um: 1}}\n"), "mrac-loop", 2,
       "loop.guard.max_eror_um: unknown key"},
      {"--config " + yaml("run.yaml", "experiment: {duration: -1}\n") + " --run", "mrac-loop", 2, "experiment.duration_s = -1 s"},
      {"--config " + yaml("ref.yaml", "experiment: {reference: square}\n"), "mrac-estimator", 2,
       "reference = 'square' is unknown (allowed: triangle, sine, raster, move, table, excitation)"},
      // A payload change asked for at or after the run's end: refused by the services' YAML
      // as by mrac sim (one check, loop::validate_change_time).
      {"--config " + yaml("late.yaml", "experiment: {duration: 10, change_time: 20}\n") + " --run", "mrac-loop", 2,
       "experiment.change_time_s = 20 s is out of range [0, 10): at or after the end of the run (experiment.duration_s = 10 s)"},
      {"sim --no-progress --config " + yaml("late.yaml", "experiment: {duration: 10, change_time: 20}\n"), "mrac", 2,
       "experiment.change_time_s = 20 s is out of range [0, 10): at or after the end of the run (experiment.duration_s = 10 s)"},
  };
  for (const Row& r : rows) {
    const std::string bin = std::string(r.binary) == "mrac" ? std::string(MRAC_BIN)
                                                            : std::string(NANOMRAC_BIN_DIR "/") + r.binary;
    const auto res = nanomrac::testing::run_command("NANOMRAC_DOMAIN=231 " + bin + " " + r.command + " 2>&1");
    EXPECT_EQ(res.code, r.code) << r.binary << " " << r.command << "\n" << res.out;
    EXPECT_NE(res.out.find(r.words), std::string::npos) << r.binary << " " << r.command << "\n" << res.out;
    EXPECT_LT(res.out.size(), 2000u) << "an oversized value echoed: " << r.command.substr(0, 60);
  }
  const auto env = nanomrac::testing::run_command("NANOMRAC_DOMAIN=4294967297 " NANOMRAC_BIN_DIR "/mrac-loop 2>&1");
  EXPECT_EQ(env.code, 2) << env.out;
  EXPECT_NE(env.out.find("NANOMRAC_DOMAIN = '4294967297' is not an integer in [0, 232]"), std::string::npos) << env.out;
}

// One table of ambiguous or bad YAML (tests/support/bad_yaml.json, which the gateway's test
// reads too): every reader of a configuration refuses each case the same way, exit 2 with
// the same words — one reader (common/config/yaml_file.hpp) behind all of them.
TEST(Validation, TheSameBadYamlIsRefusedTheSameWayByEveryProgram) {
  std::ifstream in(NANOMRAC_BAD_YAML);
  ASSERT_TRUE(in) << NANOMRAC_BAD_YAML;
  const auto table = nlohmann::json::parse(in);
  ASSERT_GE(table["cases"].size(), 6u);
  const std::string dir = ::testing::TempDir() + "nanomrac_badyaml_dir_" + std::to_string(::getpid());
  std::system(("mkdir -p " + dir).c_str());
  const std::vector<std::pair<std::string, std::string>> programs = {
      {MRAC_BIN, "design --config"},
      {MRAC_BIN, "sim --no-progress --duration 0.01 --config"},
      {NANOMRAC_BIN_DIR "/mrac-loop", "--config"},
      {NANOMRAC_BIN_DIR "/mrac-estimator", "--config"},
      {NANOMRAC_BIN_DIR "/mrac-plant", "--config"},
      {NANOMRAC_BIN_DIR "/mrac-recorder", "--config"},
      {NANOMRAC_BIN_DIR "/mrac-gateway", "--tokens /dev/null --config"},  // the configuration is read first
  };
  int checked = 0;
  for (const auto& c : table["cases"]) {
    const std::string name = c["name"];
    const std::string path = c["yaml"].is_null() ? dir : yaml("bad_" + name + ".yaml", c["yaml"].get<std::string>());
    for (const auto& [bin, args] : programs) {
      const auto res = nanomrac::testing::run_command("NANOMRAC_DOMAIN=231 timeout 20 " + bin + " " + args + " " + path +
                                                      " 2>&1 </dev/null");
      const std::string what = name + ": " + bin.substr(bin.rfind('/') + 1) + " " + args + "\n" + res.out;
      EXPECT_EQ(res.code, 2) << what;
      EXPECT_NE(res.out.find(c["words"].get<std::string>()), std::string::npos) << what;
      ++checked;
    }
  }
  EXPECT_EQ(checked, static_cast<int>(table["cases"].size() * programs.size()));
}

// The key table of the docs is the field table (fields.def), not a copy kept by hand.
TEST(ConfigKeys, TheDocsTableIsTheFieldTable) {
  const auto r = nanomrac::testing::run_command(std::string(MRAC_BIN) + " config keys --markdown 2>&1");
  ASSERT_EQ(r.code, 0) << r.out;
  std::ifstream f(std::string(NANOMRAC_SOURCE_DIR) + "/docs/configuration.md");
  ASSERT_TRUE(f) << "docs/configuration.md";
  std::stringstream ss;
  ss << f.rdbuf();
  const std::string doc = ss.str();
  const std::string begin = "<!-- mrac config keys --markdown -->\n", end = "<!-- end of mrac config keys -->";
  const auto a = doc.find(begin), b = doc.find(end);
  ASSERT_NE(a, std::string::npos);
  ASSERT_NE(b, std::string::npos);
  EXPECT_EQ(doc.substr(a + begin.size(), b - a - begin.size()), r.out)
      << "regenerate the table: mrac config keys --markdown";
  EXPECT_NE(r.out.find("| `loop.max_theta_jump` |  | 0.5 | (0, 10] |"), std::string::npos) << r.out;
}
