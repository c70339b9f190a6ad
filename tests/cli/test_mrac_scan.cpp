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

// Any mrac subcommand, stderr with stdout.
nanomrac::testing::CommandResult mrac_scan_like(const std::string& args) {
  return nanomrac::testing::run_command(std::string(MRAC_BIN) + " " + args + " 2>&1");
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

// The configuration's stage section is the scan's stage: its grating's pitch is the one the
// image measures, its coupling moves axis y, and --pitch still overrides it; --csv holds every
// sample of both axes; a bad stage value is refused naming its key and range.
TEST(MracScanCli, TheStageSectionIsTheScansStage) {
  const std::string dir = testing::TempDir() + "mrac_scan_stage_" + std::to_string(::getpid());
  ::mkdir(dir.c_str(), 0755);
  const auto write = [&](const std::string& name, const std::string& text) {
    std::ofstream(dir + "/" + name) << text;
    return dir + "/" + name;
  };
  const std::string two = write("two.yaml", "stage:\n  surface:\n    pitch_um: 2\n  coupling:\n    x_to_y: 0\n    y_to_x: 0\n");
  const std::string csv = dir + "/samples.csv";
  auto r = mrac_scan("--lines 24 --pixels 128 --json --config " + two + " --csv " + csv, false);
  ASSERT_EQ(r.code, 0) << r.out;
  auto j = nlohmann::json::parse(r.out);
  EXPECT_EQ(j["scan"]["grating_pitch_um"].get<double>(), 2.0);
  EXPECT_NEAR(j["frames"][0]["pitch_um"].get<double>(), 2.0, 0.04);
  const double settle_uncoupled = j["frames"][0]["settle_mean_ms"].get<double>();
  // The CSV: a header and both axes of every sample, axis y's reference its staircase.
  std::ifstream in(csv);
  std::string line;
  std::getline(in, line);
  EXPECT_EQ(line, "k,t_s,axis,r_um,y_m_um,y_um,u_v");
  std::size_t rows = 0, y_rows = 0;
  while (std::getline(in, line)) {
    ++rows;
    unsigned long long k = 0;
    double t = 0;
    int axis = -1;
    ASSERT_EQ(std::sscanf(line.c_str(), "%llu,%lf,%d", &k, &t, &axis), 3) << line;
    ASSERT_EQ(k, (rows - 1) / 2) << line;
    ASSERT_EQ(axis, static_cast<int>((rows - 1) % 2)) << line;
    y_rows += axis == 1;
  }
  EXPECT_EQ(rows, 2 * j["scan"]["samples"].get<std::size_t>());
  EXPECT_EQ(y_rows, j["scan"]["samples"].get<std::size_t>());
  // The default stage's coupling (1 % x -> y) disturbs axis y: its steps settle later, or never.
  r = mrac_scan("--lines 24 --pixels 128 --json --pitch 2", false);
  ASSERT_EQ(r.code, 0) << r.out;
  j = nlohmann::json::parse(r.out);
  EXPECT_EQ(j["scan"]["grating_pitch_um"].get<double>(), 2.0);
  EXPECT_TRUE(j["frames"][0]["unsettled"].get<int>() > 0 || j["frames"][0]["settle_mean_ms"].get<double>() > settle_uncoupled)
      << r.out;
  // --pitch overrides the configuration's.
  r = mrac_scan("--lines 24 --pixels 128 --json --pitch 1 --config " + two, false);
  ASSERT_EQ(r.code, 0) << r.out;
  EXPECT_EQ(nlohmann::json::parse(r.out)["scan"]["grating_pitch_um"].get<double>(), 1.0);
  for (const auto& [yaml, want] :
       {std::pair{"stage:\n  coupling:\n    x_to_y: 0.3\n", "stage.coupling.x_to_y = 0.3 um/um is out of range [-0.2, 0.2]"},
        std::pair{"stage:\n  surface:\n    duty: 1.5\n", "stage.surface.duty = 1.5 is out of range (0, 1)"},
        std::pair{"stage:\n  surface:\n    kind: dots\n", "stage.surface.kind = 'dots' is unknown (allowed: flat, lines, grid)"},
        std::pair{"stage:\n  y:\n    b0: -1\n", "stage.y.b0 = -1 is out of range (0, 1e+12]"},
        std::pair{"stage:\n  axes: 4\n", "stage.axes = 4 is out of range [2, 3]"},
        std::pair{"stage:\n  w:\n    b0: 1\n", "stage.w"}}) {
    r = mrac_scan("--lines 8 --pixels 32 --config " + write("bad.yaml", yaml));
    EXPECT_EQ(r.code, 2) << yaml << r.out;
    EXPECT_NE(r.out.find(want), std::string::npos) << want << "\n" << r.out;
  }
}

// `mrac wave`: a table on x (held points, a divider, repeats) and a sine on y, started on the same
// sample; the CSV's references are the table's points and the sine's, exactly; a table over
// 262 144 points and bad lines are refused naming them.
TEST(MracWaveCli, ATableAndASineFromOneStart) {
  const std::string dir = testing::TempDir() + "mrac_wave_" + std::to_string(::getpid());
  ::mkdir(dir.c_str(), 0755);
  const std::string table = dir + "/x.txt", csv = dir + "/w.csv";
  std::ofstream(table) << "# a staircase\n0\n0.5\n1.0\n\n0.25\n";
  auto r = mrac_scan_like("wave --x-table " + table + " --divider 4 --repeats 2 --y-sine 0.5,100 --cycles 3 --json --csv " + csv);
  ASSERT_EQ(r.code, 0) << r.out;
  const auto j = nlohmann::json::parse(r.out);
  EXPECT_EQ(j["axes"][0]["waveform"], "table");
  EXPECT_EQ(j["axes"][0]["points"], 4);
  EXPECT_EQ(j["axes"][1]["waveform"], "sine");
  const std::uint64_t k0 = j["wave"]["lead_in"].get<std::uint64_t>();
  std::ifstream in(csv);
  std::string line;
  std::getline(in, line);
  ASSERT_EQ(line, "k,t_s,axis,r_um,y_m_um,y_um,u_v");
  const double pts[] = {0.0, 0.5, 1.0, 0.25};
  std::size_t table_checked = 0, sine_samples = 0;
  double sine_max = 0.0;
  while (std::getline(in, line)) {
    unsigned long long k = 0;
    double t = 0, ref = 0;
    int axis = -1;
    ASSERT_EQ(std::sscanf(line.c_str(), "%llu,%lf,%d,%lf", &k, &t, &axis, &ref), 4) << line;
    if (k < k0) continue;
    const std::uint64_t i = k - k0;
    if (axis == 0) {
      // 4 points x 4 samples, twice; then the last point held.
      EXPECT_EQ(ref, i < 32 ? pts[(i / 4) % 4] : 0.25) << "k " << k;
      ++table_checked;
    } else if (i < 3 * 400) {  // 3 cycles of 100 Hz at 40 kHz
      sine_max = std::max(sine_max, std::abs(ref));
      ++sine_samples;
      if (i == 100) {
        EXPECT_NEAR(ref, 0.5, 1e-12);  // a quarter period: the crest
      }
    }
  }
  EXPECT_EQ(table_checked, j["wave"]["samples"].get<std::size_t>() - k0);
  EXPECT_EQ(sine_samples, 1200u);
  EXPECT_NEAR(sine_max, 0.5, 1e-9);
  EXPECT_TRUE(j["axes"][1]["rmse_um"].is_number());
  // Over the limit, a bad line, both waveforms on one axis, none at all.
  {
    std::ofstream big(dir + "/big.txt");
    for (int i = 0; i < 262145; ++i) big << "0\n";
  }
  for (const auto& [args, want] :
       {std::pair{std::string("wave --x-table ") + dir + "/big.txt", std::string("table: 262145 points, out of range [1, 262144]")},
        std::pair{std::string("wave --x-table ") + csv, std::string("line 1 'k,t_s,axis,r_um,y_m_um,y_um,u_v' is not a point in um")},
        std::pair{std::string("wave --x-table ") + table + " --x-sine 1,50", std::string("--x-table and --x-sine: one waveform per axis")},
        std::pair{std::string("wave --y-sine 1"), std::string("--y-sine = '1': AMPLITUDE,FREQUENCY[,OFFSET]")},
        std::pair{std::string("wave"), std::string("no waveform")}}) {
    r = mrac_scan_like(args);
    EXPECT_EQ(r.code, 2) << args << "\n" << r.out;
    EXPECT_NE(r.out.find(want), std::string::npos) << want << "\n" << r.out;
  }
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
  for (const auto& [args, want] : {std::pair{"--axis w", "--axis = 'w': one of x, y, z"},
                                   std::pair{"--axis z", "--axis = z: the stage has 2 axes (stage.axes = 2 in the configuration)"}, std::pair{"--distance 0", "--distance = 0"},
                                   std::pair{"--distance 80", "beyond axis x's travel [-50, 50] um"},
                                   std::pair{"--jerk -1", "limits.j_um_s3 = -1 must be > 0"}, std::pair{"--band 0", "--band = 0"}}) {
    r = nanomrac::testing::run_command(std::string(MRAC_BIN) + " move " + args + " 2>&1");
    EXPECT_EQ(r.code, 2) << args << ": " << r.out;
    EXPECT_NE(r.out.find(want), std::string::npos) << args << ": " << r.out;
  }
}

}  // namespace
