// `mrac scan` (clients/mrac/scan_command.hpp): a small offline frame as JSON with the figures
// and the measured pitch, its PNGs, the progress kept off stdout, and refusals that name the value.
#include <cstdio>
#include <fstream>
#include <string>
#include <sys/stat.h>
#include <unistd.h>

#include <gtest/gtest.h>
#include <nlohmann/json.hpp>

#include "support/run_command.hpp"

namespace {

nanomrac::testing::CommandResult mrac_scan(const std::string& args, bool merge_stderr = true) {
  return nanomrac::testing::run_command(std::string(MRAC_BIN) + " scan --no-progress " + args +
                                        (merge_stderr ? " 2>&1" : " 2>/dev/null"));
}

TEST(MracScanCli, AFrameAsJsonWithItsFiguresAndImages) {
  const std::string base = testing::TempDir() + "mrac_scan_" + std::to_string(::getpid());
  const auto r = mrac_scan("--lines 24 --pixels 128 --json --png " + base, false);
  ASSERT_EQ(r.code, 0) << r.out;
  const auto j = nlohmann::json::parse(r.out);
  ASSERT_EQ(j["frames"].size(), 1u);
  const auto& f = j["frames"][0];
  for (const char* k : {"rms_err_um", "rms_err_pct", "max_err_um", "mismatch_px", "mismatch_measured_px", "settle_mean_ms",
                        "pitch_um", "usable_fraction"})
    EXPECT_TRUE(f[k].is_number()) << k;
  EXPECT_NEAR(f["pitch_um"].get<double>(), 1.0, 0.02);
  // Every sample of the frame, and the imager's lag held past its end.
  EXPECT_EQ(j["scan"]["trajectory_samples"].get<double>(), j["scan"]["scan_s"].get<double>() * 40000.0);
  EXPECT_EQ(j["scan"]["samples"].get<double>(), j["scan"]["trajectory_samples"].get<double>() + j["scan"]["imager_lag"].get<double>());
  // The paper's design: Wm 31.8 samples + 0.5 - Wa 8.2 = 24.1, and 8.2: ceil(24.1 + 8.2) + 1.
  EXPECT_EQ(j["scan"]["imager_lag"].get<int>(), 34);
  EXPECT_LT(j["scan"]["wall_s"].get<double>(), j["scan"]["scan_s"].get<double>());
  ASSERT_EQ(j["axes"].size(), 2u);
  EXPECT_GT(j["axes"][1]["theta_applied"].get<int>(), 0);
  for (const char* s : {"trace-cmd", "retrace-cmd", "trace-meas", "retrace-meas"}) {
    struct stat st {};
    const std::string png = base + "-frame0-" + s + ".png";
    ASSERT_EQ(::stat(png.c_str(), &st), 0) << png;
    EXPECT_GT(st.st_size, 1000) << png;
    std::ifstream in(png, std::ios::binary);
    char sig[8] = {};
    in.read(sig, 8);
    EXPECT_EQ(std::string(sig + 1, 3), "PNG") << png;
  }
}

TEST(MracScanCli, WhatCannotBeScannedIsNamed) {
  auto r = mrac_scan("--line-rate 60");
  EXPECT_EQ(r.code, 2) << r.out;
  EXPECT_NE(r.out.find("raster.line_rate_hz = 60 gives 666.667 samples per line"), std::string::npos) << r.out;
  r = mrac_scan("--line-rate 200 --pixels 256");
  EXPECT_EQ(r.code, 2) << r.out;
  EXPECT_NE(r.out.find("each pixel needs a sample of its own"), std::string::npos) << r.out;
  r = mrac_scan("--line-rate 200 --pixels 64");
  EXPECT_EQ(r.code, 2) << r.out;
  EXPECT_NE(r.out.find("raster.line_rate_hz = 200: the loop cannot follow it"), std::string::npos) << r.out;
  r = mrac_scan("--range 140");
  EXPECT_EQ(r.code, 2) << r.out;
  EXPECT_NE(r.out.find("beyond axis x's travel"), std::string::npos) << r.out;
  r = mrac_scan("--frames 0");
  EXPECT_EQ(r.code, 2) << r.out;
  EXPECT_NE(r.out.find("raster.frames = 0"), std::string::npos) << r.out;
  r = mrac_scan("--slow zigzag");
  EXPECT_EQ(r.code, 2) << r.out;
  EXPECT_NE(r.out.find("raster.slow = 'zigzag' is unknown"), std::string::npos) << r.out;
}

// `mrac move`: a step's settling as JSON (the stage's, the reference model's, the profile's),
// the text line, and bad moves named.
TEST(MracMoveCli, AStepsSettlingAsJsonAndBadMovesNamed) {
  auto r = nanomrac::testing::run_command(std::string(MRAC_BIN) + " move --step --json 2>/dev/null");
  ASSERT_EQ(r.code, 0) << r.out;
  const auto j = nlohmann::json::parse(r.out);
  const auto& st = j["settle_ms"];
  ASSERT_TRUE(st["stage"].is_number() && st["reference_model"].is_number()) << r.out;
  EXPECT_GT(st["stage"].get<double>(), 1.0);
  EXPECT_LT(st["stage"].get<double>(), 2.0 * st["reference_model"].get<double>());
  EXPECT_EQ(j["move"]["axis"], "x");
  r = nanomrac::testing::run_command(std::string(MRAC_BIN) + " move --axis y --distance 0.5 2>&1");
  ASSERT_EQ(r.code, 0) << r.out;
  EXPECT_NE(r.out.find("move of axis y by 0.5 um (jerk-limited): settles to +-1 % in "), std::string::npos) << r.out;
  for (const auto& [args, want] : {std::pair{"--axis z", "--axis = 'z': one of x, y"}, std::pair{"--distance 0", "--distance = 0"},
                                   std::pair{"--distance 80", "beyond axis x's travel [-50, 50] um"},
                                   std::pair{"--jerk -1", "limits.j_um_s3 = -1 must be > 0"}, std::pair{"--band 0", "--band = 0"}}) {
    r = nanomrac::testing::run_command(std::string(MRAC_BIN) + " move " + args + " 2>&1");
    EXPECT_EQ(r.code, 2) << args << ": " << r.out;
    EXPECT_NE(r.out.find(want), std::string::npos) << args << ": " << r.out;
  }
}

}  // namespace
