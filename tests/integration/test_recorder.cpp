// mrac-recorder as a real process beside mrac-plant, mrac-estimator and mrac-loop on
// loopback (private DDS domain per test): what it records equals what the loop and the
// estimator published — and the offline run — bit for bit, under CPU load; a recorder
// killed with SIGKILL leaves a readable prefix that `mrac record recover` makes whole; a
// full disk (a file size limit) stops only the file; `mrac replay` with the recorded
// settings reproduces the recorded estimates exactly.
#include <sys/stat.h>

#include <chrono>
#include <cmath>
#include <csignal>
#include <cstdio>
#include <cstring>
#include <filesystem>
#include <set>
#include <thread>

#include <gtest/gtest.h>
#include <nlohmann/json.hpp>

#include "dds/json.hpp"
#include "mcap/mcap.hpp"
#include "recording.hpp"
#include "scan/analysis.hpp"
#include "sim/experiment.hpp"
#include "sim/scan.hpp"
#include "support/run_command.hpp"
#include "support/stage.hpp"

namespace msg = nanomrac::msg;
namespace nl = nanomrac::loop;
namespace nt = nanomrac::testing;
namespace ncfg = nanomrac::config;
namespace mcap = nanomrac::mcap;
namespace fs = std::filesystem;
using namespace std::chrono_literals;

namespace {

// The plant, the estimator, the loop and the recorder (into rec_dir, with rec_args; under
// `wrap`, e.g. "prlimit --fsize=N --") as one stack of the launcher (nt::Daemons).
using Stack = nt::Daemons;

// Started and awaited (mrac ctl wait --recorder). A secured stage that is not up within
// 30 s is started again, at most twice (as nt::Daemons::start: Fast DDS 2.9 with security rarely
// leaves a pair of participants that never talks — CI saw the recorder and the estimator
// so, for a whole run).
Stack start_stack(nt::Stage& s, const std::string& rec_dir, const std::vector<std::string>& rec_args = {},
                  const std::string& wrap = {}) {
  Stack::Options o;
  o.services = {"plant", "estimator", "loop", "recorder"};
  o.recordings = rec_dir;
  for (const auto& a : rec_args) o.args.push_back("recorder:" + a);
  if (!wrap.empty()) o.wrap.push_back("recorder:" + wrap);
  for (int attempt = 0;; ++attempt) {
    Stack k = Stack::launch(s, o);
    if (!k.rec) return k;  // the launch failed, and said why
    // Up, by `mrac ctl wait --recorder` (clients/mrac/readiness.hpp, what every launcher
    // waits with): the four answer commands, the loop has its plant and its estimator, and
    // the recorder reads the loop's and the estimator's writers (each pair of participants
    // discovers the other on its own).
    const std::string log = s.dir() + "wait" + std::to_string(attempt) + ".log";
    nt::Process wait(NANOMRAC_BIN_DIR "/mrac",
                     {"ctl", "--domain", std::to_string(s.domain()), "--timeout", attempt < 2 ? "30" : "60", "wait",
                      "--recorder"},
                     s.env("mrac-test"), log);
    // And this test's own participant reaches the four (another pair of participants).
    if (wait.wait(120s) == 0 && s.client().wait_for_services(4, attempt < 2 ? 30s : 60s)) return k;
    if (!s.secured() || attempt == 2) {
      ADD_FAILURE() << "the stage is not up: " << nt::read_file(log) << s.log("mrac-loop") << s.log("mrac-estimator")
                    << s.log("mrac-recorder");
      return k;
    }
    std::fprintf(stderr, "[test] the secured stage is not up within 30 s (%s): starting it again\n",
                 nt::read_file(log).c_str());
    k.stop(false);
  }
}

// Stopped: mrac stack down (each service SIGTERM; the exit codes are not this file's subject).
void stop_stack(Stack& k) { k.stop(false); }

// A lockstep run; its DAQ the plant service over DDS (daq_dds: the first test's, the whole
// data plane recorded) or the loop's own twin (the other tests: the recorder's files,
// parts, disk and commands are their subject, and a DDS round trip per sample made their
// runs most of their time).
ncfg::ServiceConfig lockstep(bool daq_dds = false) {
  ncfg::ServiceConfig c;
  c.loop.clock = ncfg::LoopSettings::Clock::kLockstep;
  c.loop.daq = daq_dds ? ncfg::LoopSettings::Daq::kDds : ncfg::LoopSettings::Daq::kTwin;
  // Virtual time: on a machine this loaded (the tests' busy processes, other tests) a
  // process can stall for over a second; these tests are about the recorder, not the
  // loop's DAQ timeout (tested in test_services.cpp).
  c.loop.daq_timeout_ms = 10000;
  c.loop.estimator_timeout_ms = 15000;
  return c;
}

/// The newest recording of a run in `dir`; waits until it is complete (the recorder closes
/// a run's file 2 s after its summary) when `complete`.
std::string run_file(const std::string& dir, std::uint64_t run_id, bool complete, std::chrono::seconds timeout) {
  char stem[32];
  std::snprintf(stem, sizeof stem, "run-%06llu-", static_cast<unsigned long long>(run_id));
  std::string found;
  // A file the recorder finishes is polled (nothing signals it): nt::eventually's poll.
  (void)nt::eventually("the run's file", timeout, [&] {
    std::error_code ec;
    found.clear();
    for (const auto& e : fs::directory_iterator(dir, ec))
      if (e.path().filename().string().rfind(stem, 0) == 0) found = e.path().string();
    if (found.empty()) return false;
    if (!complete) return true;
    try {
      return mcap::Reader(found).scan().has_summary;
    } catch (const std::exception&) {
      return false;
    }
  });
  return found;
}

/// The recorder's newest status as seen on nanomrac/recorder/status.
std::optional<msg::RecorderStatus> recorder_status(nt::Stage& s, std::chrono::milliseconds wait,
                                                   const std::function<bool(const msg::RecorderStatus&)>& pred) {
  nanomrac::dds::Reader<msg::RecorderStatus> r(s.participant(),
                                                                              nanomrac::dds::topics::kRecorderStatus);
  std::optional<msg::RecorderStatus> last;
  const auto end = std::chrono::steady_clock::now() + wait;
  msg::RecorderStatus st;
  // Each status as it arrives (a take that waits for data), until one satisfies pred.
  for (auto now = std::chrono::steady_clock::now(); now < end; now = std::chrono::steady_clock::now()) {
    if (!r.take(st, std::chrono::duration_cast<std::chrono::microseconds>(end - now))) break;
    last = st;
    if (pred(*last)) return last;
  }
  return last;
}

std::uint64_t channel_count(const mcap::Scan& sc, const char* topic) {
  for (const auto& [id, c] : sc.channels)
    if (c.topic == topic) {
      auto it = sc.statistics.channel_message_counts.find(id);
      return it == sc.statistics.channel_message_counts.end() ? 0 : it->second;
    }
  return 0;
}

// Until `holds()` is true of a file the recorder is writing (readable up to its last
// complete chunk; a read that meets the chunk being written throws and is tried again).
template <typename Pred>
::testing::AssertionResult until_in_file(Pred holds, std::chrono::seconds timeout) {
  return nt::eventually("the file to hold it", timeout, [&] {
    try {
      return holds();
    } catch (const std::exception&) {
      return false;
    }
  });
}

}  // namespace

// The acceptance test of the recorder: a lockstep run next to two busy processes (started
// and ended by this test) is recorded completely — as many sample blocks as the loop says
// it published, every estimate and theta_c the estimator published, no sequence gap — and
// the decoded samples and estimates equal the offline run bit for bit.
TEST(Recorder, LockstepRunUnderLoadIsRecordedCompletelyAndEqualsTheOfflineRun) {
  nt::Stage s(41);
  const std::string dir = s.dir() + "rec";
  Stack k = start_stack(s, dir);
  const auto cfg = lockstep(/*daq_dds=*/true);
  nl::RunSpec spec = nl::preset("payload-step");
  spec.duration_s = 1.0;
  spec.change_time_s = 0.5;
  std::optional<msg::RunSummary> sum;
  std::uint64_t run_id = 0;
  {
    nt::CpuLoad load(1);  // one busy process of its own beside whatever else the machine runs
    ASSERT_TRUE(s.configure(cfg).accepted());
    const auto r = s.start_run(spec);
    ASSERT_TRUE(r.accepted()) << r.reason().to_string();
    run_id = r.run_id();
    sum = s.summary(run_id, 240s);
  }
  ASSERT_TRUE(sum.has_value());
  ASSERT_EQ(nanomrac::dds::to_string(sum->end()), "completed") << sum->reason().to_string();
  const std::string file = run_file(dir, run_id, true, 30s);
  ASSERT_FALSE(file.empty()) << "no recording of run " << run_id << "\n" << s.log("mrac-recorder");
  const auto rec = nanomrac::cli::load_run(file, run_id);
  EXPECT_TRUE(rec.scan.has_summary) << s.log("mrac-recorder");
  EXPECT_TRUE(rec.scan.problems.empty());
  EXPECT_EQ(rec.blocks, sum->blocks_published()) << "sample blocks recorded vs published by the loop";
  EXPECT_EQ(channel_count(rec.scan, "nanomrac/samples"), sum->blocks_published()) << "duplicates or losses";
  EXPECT_EQ(rec.sample_gaps, 0u);
  const std::uint64_t n = spec.samples(cfg.estimator.spec.fs);
  ASSERT_EQ(rec.y.size(), n);
  ASSERT_TRUE(rec.info.has_value());
  EXPECT_EQ(rec.info->run_id(), run_id);

  auto sim = nanomrac::sim::from_config(cfg, spec);
  sim.record_every = 1;
  const auto off = nanomrac::sim::run(sim);
  std::uint64_t differ = 0;
  for (std::uint64_t i = 0; i < n; ++i) differ += std::memcmp(&rec.y[i], &off.trace.y[i], sizeof(double)) != 0;
  EXPECT_EQ(differ, 0u) << "recorded ADC samples that differ from the offline run; the run's summary: "
                        << sum->reason().to_string() << "\n"
                        << s.log("mrac-loop") << s.log("mrac-estimator");
  const std::uint64_t slots = n / static_cast<std::uint64_t>(cfg.estimator.map_every);
  EXPECT_EQ(rec.slots.size(), slots) << "mapping slots (estimates and theta_c) recorded vs published";
  std::uint64_t est_differ = 0;
  for (const auto& e : rec.slots)
    est_differ += e.b0() != off.trace.b0[e.k()] || e.a1() != off.trace.a1[e.k()] || e.a0() != off.trace.a0[e.k()];
  EXPECT_EQ(est_differ, 0u) << "recorded estimates that differ from the offline run";
  // Every message of the file in sequence on its channel: the recorder lost nothing it received.
  mcap::Reader rd(file);
  std::map<std::uint16_t, std::uint32_t> last;
  std::uint64_t seq_gaps = 0;
  const std::uint16_t samples_ch = 1;
  rd.for_each_message([&](const mcap::MessageView& m) {
    if (m.channel_id == samples_ch && last.count(m.channel_id) && m.sequence != last[m.channel_id] + 1) ++seq_gaps;
    last[m.channel_id] = m.sequence;
    return true;
  });
  EXPECT_EQ(seq_gaps, 0u);
  // The file says what it holds: metadata, the configuration attachment.
  bool has_run = false, has_summary = false;
  for (const auto& m : rec.scan.metadata) {
    has_run = has_run || (m.name == "run" && m.entries.at("run_id") == std::to_string(run_id));
    has_summary = has_summary || (m.name == "summary" && m.entries.at("blocks_published") ==
                                                             std::to_string(sum->blocks_published()));
  }
  EXPECT_TRUE(has_run);
  EXPECT_TRUE(has_summary);
  ASSERT_EQ(rec.scan.attachments.size(), 1u);
  const auto back = ncfg::parse_service_config(rec.scan.attachments[0].data, "configuration.yaml");
  EXPECT_EQ(back.estimator.law.gamma, cfg.estimator.law.gamma);
  EXPECT_EQ(back.loop.clock, cfg.loop.clock);
  const auto st = recorder_status(s, 3s, [](const msg::RecorderStatus& x) { return x.files_closed() >= 1; });
  ASSERT_TRUE(st.has_value());
  EXPECT_EQ(st->lost(), 0u);
  EXPECT_GE(st->files_closed(), 1u);

  // What-if replay with the recorded settings reproduces the recorded estimates exactly;
  // another law does not.
  const auto same = nt::run_command(NANOMRAC_BIN_DIR "/mrac replay " + file + " --json --expect-identical");
  EXPECT_EQ(same.code, 0) << same.out;
  const auto j = nlohmann::json::parse(same.out);
  EXPECT_TRUE(j["all_identical"].get<bool>());
  EXPECT_EQ(j["identical"].get<std::uint64_t>(), slots);
  EXPECT_EQ(j["theta_c_identical"].get<std::uint64_t>(), slots);
  const auto other = nt::run_command(NANOMRAC_BIN_DIR "/mrac replay " + file + " --json --law gradient --gamma 5e5,5,5e6");
  EXPECT_EQ(other.code, 0) << other.out;
  EXPECT_FALSE(nlohmann::json::parse(other.out)["all_identical"].get<bool>());
  // The report of the recording gives the loop's own tracking numbers.
  const auto rep = nt::run_command(NANOMRAC_BIN_DIR "/mrac report " + file + " --json --plot " + s.dir() + "fig");
  ASSERT_EQ(rep.code, 0) << rep.out;
  const auto rj = nlohmann::json::parse(rep.out);
  EXPECT_EQ(rj["tracking_last_second"]["rmse_um"].get<double>(), sum->rmse_um());
  EXPECT_TRUE(fs::exists(s.dir() + "fig_estimates.png"));
  EXPECT_TRUE(fs::exists(s.dir() + "fig_response.png"));
  // The recorder's schemas are this build's IDL: no word of another one.
  const auto plain = nt::run_command(NANOMRAC_BIN_DIR "/mrac report " + file + " 2>&1");
  ASSERT_EQ(plain.code, 0) << plain.out;
  EXPECT_EQ(plain.out.find("another idl"), std::string::npos) << plain.out;
  stop_stack(k);
}

// A raster scan's recording: its lines (nanomrac/scan/line) are in the file, and `mrac report`
// gives the frame the offline scan of the same configuration gives, bit for bit in its figures
// (and the grating's pitch from its image), with the frame's images as PNGs.
TEST(Recorder, AScanRecordingReportsTheOfflineScansFrame) {
  nt::Stage s(30);
  const std::string dir = s.dir() + "rec";
  Stack k = start_stack(s, dir);
  const auto cfg = lockstep();  // the stage's twin in mrac-loop
  ASSERT_TRUE(s.configure(cfg).accepted());
  nl::RunSpec spec = nl::preset("stationary-1");
  spec.reference = nl::ReferenceKind::kRaster;
  spec.lines = 6;
  spec.pixels = 48;
  const auto r = s.start_run(spec);
  ASSERT_TRUE(r.accepted()) << r.reason().to_string();
  const auto sum = s.summary(r.run_id(), 180s);
  ASSERT_TRUE(sum.has_value());
  ASSERT_EQ(nanomrac::dds::to_string(sum->end()), "completed") << sum->reason().to_string();
  const std::string file = run_file(dir, r.run_id(), true, 30s);
  ASSERT_FALSE(file.empty()) << "no recording of run " << r.run_id() << "\n" << s.log("mrac-recorder");
  const auto rec = nanomrac::cli::load_run(file, r.run_id());
  EXPECT_EQ(rec.lines.size(), 6u) << "the scan's lines in the file";
  const nanomrac::sim::ScanConfig sc = nanomrac::sim::scan_config(nanomrac::sim::from_config(cfg, spec));
  const nanomrac::sim::ScanResult off = nanomrac::sim::scan(sc);
  ASSERT_EQ(off.frames.size(), 1u);
  const auto& fm = off.frames[0].m;
  const auto rep = nt::run_command(NANOMRAC_BIN_DIR "/mrac report " + file + " --json --plot " + s.dir() + "scan");
  ASSERT_EQ(rep.code, 0) << rep.out;
  const auto rj = nlohmann::json::parse(rep.out);
  ASSERT_EQ(rj["scan"]["frames"].size(), 1u) << rep.out;
  const auto& f = rj["scan"]["frames"][0];
  EXPECT_EQ(f["lines"].get<int>(), 6);
  EXPECT_EQ(f["rms_err_um"].get<double>(), fm.rms_err_um);
  EXPECT_EQ(f["max_err_um"].get<double>(), fm.max_err_um);
  EXPECT_EQ(f["mismatch_px"].get<double>(), fm.mismatch_px);
  EXPECT_EQ(f["mismatch_measured_px"].get<double>(), fm.mismatch_measured_px);
  EXPECT_EQ(f["unsettled"].get<unsigned>(), fm.unsettled);
  const nanomrac::scan::Trajectory t(sc.trajectory);
  const double pitch = nanomrac::scan::grating_pitch(off.frames[0].trace_meas, t.linear_start_um(), t.pixel_um()).pitch_um;
  if (std::isfinite(pitch)) EXPECT_EQ(f["pitch_um"].get<double>(), pitch);
  else EXPECT_TRUE(f["pitch_um"].is_null());
  for (const char* im : {"trace-cmd", "retrace-cmd", "trace-meas", "retrace-meas"})
    EXPECT_TRUE(fs::exists(s.dir() + "scan-frame0-" + im + ".png")) << im;
  const auto plain = nt::run_command(NANOMRAC_BIN_DIR "/mrac report " + file + " 2>&1");
  ASSERT_EQ(plain.code, 0) << plain.out;
  EXPECT_NE(plain.out.find("scan: 6 lines recorded of 6 x 1 (48 pixels at 50 Hz)"), std::string::npos) << plain.out;
  // Axis y's report: its own samples (as many as the offline scan's) and tracking, whose
  // whole run (under a second) is the offline scan's axis y; its truth is the stage section's.
  const auto ry = nt::run_command(NANOMRAC_BIN_DIR "/mrac report " + file + " --axis y --json");
  ASSERT_EQ(ry.code, 0) << ry.out;
  const auto jy = nlohmann::json::parse(ry.out);
  EXPECT_EQ(jy["axis"], "y");
  EXPECT_EQ(jy["samples"].get<std::uint64_t>(), off.samples);
  ASSERT_EQ(off.axes.size(), 2u);
  const double want = off.axes[1].tracking.rmse_um, got = jy["tracking_last_second"]["rmse_um"].get<double>();
  EXPECT_NEAR(got, want, 1e-12 * want) << "axis y's RMS tracking error, recorded against offline";
  EXPECT_NE(got, rj["tracking_last_second"]["rmse_um"].get<double>()) << "axis y's figures are not axis x's";
  EXPECT_EQ(jy["truth_source"], "stage section");
  EXPECT_EQ(jy["truth_before"]["b0"].get<double>(), cfg.stage.axis[1].before.b0);
  const auto rz = nt::run_command(NANOMRAC_BIN_DIR "/mrac report " + file + " --axis z 2>&1");
  EXPECT_EQ(rz.code, 2) << rz.out;
  stop_stack(k);
}

// SIGKILL mid-run: the file is readable up to its last complete chunk (flushed every
// 200 ms here), its samples are the run's first ones, exactly; `record recover` gives a
// complete file with the same messages. The loop never notices.
TEST(Recorder, KilledMidRunLeavesAReadablePrefixThatRecoverMakesWhole) {
  nt::Stage s(42);
  const std::string dir = s.dir() + "rec";
  Stack k = start_stack(s, dir, {"--flush-ms", "200"});
  const auto cfg = lockstep();
  nl::RunSpec spec = nl::preset("payload-step");
  spec.duration_s = 2.0;
  spec.change_time_s = 1.0;
  ASSERT_TRUE(s.configure(cfg).accepted());
  const auto r = s.start_run(spec);
  ASSERT_TRUE(r.accepted());
  // Killed once the file on disk holds 20 000 samples of the run (flushed every 200 ms).
  const std::string file = run_file(dir, r.run_id(), false, 120s);
  ASSERT_FALSE(file.empty());
  ASSERT_TRUE(until_in_file([&] { return nanomrac::cli::load_run(file, r.run_id()).y.size() >= 20000; }, 120s))
      << "the recorder's file never held 20 000 samples";
  k.rec->signal(SIGKILL);
  EXPECT_EQ(k.rec->wait(5s), 128 + SIGKILL);
  const auto sum = s.summary(r.run_id(), 180s);
  ASSERT_TRUE(sum.has_value());
  EXPECT_EQ(nanomrac::dds::to_string(sum->end()), "completed") << "the loop must not notice the recorder's death";
  const auto info = nt::run_command(NANOMRAC_BIN_DIR "/mrac record info --json " + file);
  ASSERT_EQ(info.code, 0) << info.out;
  const auto ij = nlohmann::json::parse(info.out);
  EXPECT_FALSE(ij["complete"].get<bool>());
  const auto prefix = nanomrac::cli::load_run(file, r.run_id());
  EXPECT_GE(prefix.y.size(), 20000u) << "less than what was flushed before the kill";
  EXPECT_LT(prefix.y.size(), spec.samples(cfg.estimator.spec.fs));
  EXPECT_EQ(prefix.first_k, 0u);
  auto sim = nanomrac::sim::from_config(cfg, spec);
  sim.record_every = 1;
  const auto off = nanomrac::sim::run(sim);
  std::uint64_t differ = 0;
  for (std::size_t i = 0; i < prefix.y.size(); ++i) differ += std::memcmp(&prefix.y[i], &off.trace.y[i], sizeof(double)) != 0;
  EXPECT_EQ(differ, 0u);
  const std::string out = s.dir() + "recovered.mcap";
  const auto rc = nt::run_command(NANOMRAC_BIN_DIR "/mrac record recover " + file + " -o " + out);
  ASSERT_EQ(rc.code, 0) << rc.out;
  mcap::Reader whole(out);
  EXPECT_TRUE(whole.scan().has_summary);
  EXPECT_TRUE(whole.scan().problems.empty());
  EXPECT_EQ(whole.scan().statistics.message_count, mcap::Reader(file).scan().statistics.message_count);
  EXPECT_EQ(nanomrac::cli::load_run(out, r.run_id()).y, prefix.y);
  k.rec.reset();
  stop_stack(k);
}

// A full disk (here: a file size limit, RLIMIT_FSIZE, as `ulimit -f` sets it): the recorder
// reports the error on its status, stops that file at its last complete record (readable),
// and lives on; the loop's run completes with nothing lost at its other readers. The limit
// leaves room for the file's header (a schema per IDL type, each the IDL's whole text: 385 kB
// with 18 topics) and a few chunks, not for the run.
TEST(Recorder, DiskFullStopsOnlyThatFileAndTheLoopRunsOn) {
  nt::Stage s(43);
  const std::string dir = s.dir() + "rec";
  Stack k = start_stack(s, dir, {"--flush-ms", "100"}, "/usr/bin/prlimit --fsize=600000 --");
  const auto cfg = lockstep();
  nl::RunSpec spec = nl::preset("payload-step");
  spec.duration_s = 1.5;
  spec.change_time_s = 0.75;
  ASSERT_TRUE(s.configure(cfg).accepted());
  const auto r = s.start_run(spec);
  ASSERT_TRUE(r.accepted());
  const auto sum = s.summary(r.run_id(), 180s);
  ASSERT_TRUE(sum.has_value());
  EXPECT_EQ(nanomrac::dds::to_string(sum->end()), "completed");
  EXPECT_EQ(sum->ring_drops(), 0u);
  const auto d = s.data(r.run_id(), sum->blocks_published(), 30s);
  EXPECT_EQ(d.y.size(), spec.samples(cfg.estimator.spec.fs)) << "the test's own reader lost samples";
  const auto st = recorder_status(s, 10s, [](const msg::RecorderStatus& x) { return x.state() == msg::STATE_FAULT; });
  ASSERT_TRUE(st.has_value());
  EXPECT_EQ(st->state(), msg::STATE_FAULT) << st->reason().to_string();
  EXPECT_NE(st->error().to_string().find("File too large"), std::string::npos) << st->error().to_string();
  EXPECT_GT(st->lost(), 0u) << "messages not written must be counted";
  EXPECT_TRUE(k.rec->running()) << "the recorder must survive a full disk";
  const std::string file = run_file(dir, r.run_id(), false, 5s);
  ASSERT_FALSE(file.empty());
  EXPECT_LE(fs::file_size(file), 600000u);
  mcap::Reader rd(file);
  EXPECT_FALSE(rd.scan().has_summary);
  EXPECT_GT(rd.scan().statistics.message_count, 0u);
  EXPECT_EQ(rd.scan().valid_end, fs::file_size(file)) << "abandoned at the end of its last complete record";
  stop_stack(k);
  EXPECT_FALSE(k.rec->running());

  // An unwritable directory is refused at start, naming it.
  const auto bad = nt::run_command(NANOMRAC_BIN_DIR "/mrac-recorder --domain " + std::to_string(s.domain()) +
                                   " --dir /proc/nanomrac-recordings 2>&1");
  EXPECT_EQ(bad.code, 1);
  EXPECT_NE(bad.out.find("/proc/nanomrac-recordings"), std::string::npos) << bad.out;
}

// A disk that is really full (a 512 KiB tmpfs, mounted by this test as root; a file's header
// alone, a schema per type each with the whole IDL, is about 270 KB): the first
// run's file stops at the full disk, the next run's file cannot even be opened; the
// recorder's counts add up all along (received = written + lost: nothing it took is
// neither), the files it made are not world-readable, and each run still completes.
TEST(Recorder, AFullDiskCountsAddUpAndTheNextRunCompletes) {
  nt::Stage s(47);
  const std::string dir = s.dir() + "tiny";
  fs::create_directories(dir);
  if (std::system(("mount -t tmpfs -o size=512k nanomrac-test " + dir + " 2>/dev/null").c_str()) != 0)
    GTEST_SKIP() << "cannot mount a tmpfs here (needs root / CAP_SYS_ADMIN): the full disk is not tested";
  struct Unmount {
    std::string d;
    ~Unmount() { (void)std::system(("umount -l " + d).c_str()); }
  } unmount{dir};
  // Chunks of 16 KiB, written as each fills: the first ones reach the disk before it is full
  // whatever the machine's pace (with 1 MiB chunks written every 100 ms, a loaded run once
  // had more than the disk's size in its first write, and nothing was written at all).
  Stack k = start_stack(s, dir, {"--flush-ms", "100", "--chunk-kib", "16", "--no-sync"});
  const auto cfg = lockstep();
  ASSERT_TRUE(s.configure(cfg).accepted());
  nl::RunSpec spec = nl::preset("stationary-1");
  spec.duration_s = 1.0;
  for (int i = 0; i < 2; ++i) {
    const auto r = s.start_run(spec);
    ASSERT_TRUE(r.accepted()) << r.reason().to_string();
    const auto sum = s.summary(r.run_id(), 180s);
    ASSERT_TRUE(sum.has_value());
    EXPECT_EQ(nanomrac::dds::to_string(sum->end()), "completed") << "run " << i;
  }
  // The counts add up whenever the recorder is between messages; the second run's messages
  // (its sample blocks and as many theta_c messages, one per block at N = 40, with no file to
  // go to) arrive as lost, not forgotten — on a loaded or secured stage seconds after its
  // summary.
  const std::uint64_t second_run = 2 * static_cast<std::uint64_t>(spec.duration_s * 40000 / msg::kBlockSamples);
  const auto st = recorder_status(s, 60s, [&](const msg::RecorderStatus& x) {
    return x.state() == msg::STATE_FAULT && x.received() > 0 && x.received() == x.written() + x.lost() &&
           x.lost() >= second_run;
  });
  ASSERT_TRUE(st.has_value());
  EXPECT_EQ(st->received(), st->written() + st->lost())
      << "received " << st->received() << ", written " << st->written() << ", lost " << st->lost();
  EXPECT_GE(st->lost(), second_run) << "the second run's messages (no file) are lost, not forgotten";
  EXPECT_GT(st->written(), 0u);
  EXPECT_NE(st->error().to_string().find("No space left"), std::string::npos) << st->error().to_string();
  for (const auto& e : fs::directory_iterator(dir))
    EXPECT_EQ(fs::status(e.path()).permissions() & fs::perms::others_read, fs::perms::none) << e.path();
  EXPECT_TRUE(k.rec->running()) << "the recorder must survive a full disk";
  stop_stack(k);
}

// `mrac record info` of a run's file: its duration and rates are the recording's own span,
// not the span back to its context (the newest state of each topic and the last commands,
// from before the file started: here the configuration and the first run's summary).
TEST(Recorder, InfoSpansTheRecordingNotItsContext) {
  nt::Stage s(48);
  const std::string dir = s.dir() + "rec";
  Stack k = start_stack(s, dir, {"--no-sync"});
  const auto cfg = lockstep();
  ASSERT_TRUE(s.configure(cfg).accepted());
  nl::RunSpec spec = nl::preset("stationary-1");
  spec.duration_s = 0.3;
  auto r = s.start_run(spec);
  ASSERT_TRUE(r.accepted());
  ASSERT_TRUE(s.summary(r.run_id(), 120s).has_value());
  ASSERT_FALSE(run_file(dir, r.run_id(), true, 30s).empty());
  const auto t0 = std::chrono::steady_clock::now();
  r = s.start_run(spec);
  ASSERT_TRUE(r.accepted());
  ASSERT_TRUE(s.summary(r.run_id(), 120s).has_value());
  const std::string file = run_file(dir, r.run_id(), true, 30s);
  ASSERT_FALSE(file.empty());
  const double wall = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  const auto info = nt::run_command(NANOMRAC_BIN_DIR "/mrac record info --json " + file);
  ASSERT_EQ(info.code, 0) << info.out;
  const auto j = nlohmann::json::parse(info.out);
  // The file opened after t0; its start is stamped to the second.
  EXPECT_LE(j["duration_s"].get<double>(), wall + 1.0) << info.out;
  EXPECT_LT(j["oldest_ns"].get<std::uint64_t>(), j["start_ns"].get<std::uint64_t>()) << "no context before the start";
  const auto text = nt::run_command(NANOMRAC_BIN_DIR "/mrac record info " + file);
  EXPECT_NE(text.out.find("context"), std::string::npos) << text.out;
  stop_stack(k);
}

// Manual recordings by command (as the gateway sends them): start, refuse a second with
// the same label, stop; the file holds the commands and states between.
TEST(Recorder, ManualRecordingByCommand) {
  nt::Stage s(44);
  const std::string dir = s.dir() + "rec";
  Stack k = start_stack(s, dir, {"--no-per-run"});
  msg::Command c = s.client().make(msg::CMD_RECORD_START);
  c.label("session-1");
  auto rep = s.call(c);
  ASSERT_TRUE(rep.accepted()) << rep.reason().to_string();
  EXPECT_EQ(rep.responder().to_string(), "mrac-recorder");
  EXPECT_NE(rep.reason().to_string().find("session-1-"), std::string::npos);
  msg::Command again = s.client().make(msg::CMD_RECORD_START);
  again.label("session-1");
  rep = s.call(again);
  EXPECT_FALSE(rep.accepted());
  EXPECT_NE(rep.reason().to_string().find("already recording"), std::string::npos) << rep.reason().to_string();
  ASSERT_TRUE(s.configure(lockstep()).accepted());
  // The configuration the loop publishes is in the file before the recording is stopped.
  std::string open_file;
  for (const auto& e : fs::directory_iterator(dir)) open_file = e.path().string();
  ASSERT_NE(open_file.find("session-1-"), std::string::npos) << open_file;
  ASSERT_TRUE(until_in_file([&] { return channel_count(mcap::Reader(open_file).scan(), "nanomrac/config") >= 1; }, 60s))
      << "the loop's configuration never reached the recording";
  msg::Command stop = s.client().make(msg::CMD_RECORD_STOP);
  stop.label("session-1");
  rep = s.call(stop);
  ASSERT_TRUE(rep.accepted()) << rep.reason().to_string();
  rep = s.call(s.client().make(msg::CMD_RECORD_STOP));
  EXPECT_FALSE(rep.accepted()) << "nothing left to stop";
  std::string file;
  for (const auto& e : fs::directory_iterator(dir)) file = e.path().string();
  ASSERT_NE(file.find("session-1-"), std::string::npos);
  mcap::Reader rd(file);
  EXPECT_TRUE(rd.scan().has_summary);
  EXPECT_GE(channel_count(rd.scan(), "nanomrac/command"), 2u);
  EXPECT_GE(channel_count(rd.scan(), "nanomrac/config"), 1u);
  stop_stack(k);
}

// Rotation by duration continues the run in parts (every part complete, together every
// sample block once); a total size limit (policy stop) refuses new recordings and says so.
TEST(Recorder, RotationInPartsAndTheTotalSizeLimit) {
  nt::Stage s(45);
  const std::string dir = s.dir() + "rec";
  Stack k = start_stack(s, dir, {"--max-file-s", "0.5"});
  const auto cfg = lockstep();
  nl::RunSpec spec = nl::preset("payload-step");
  spec.duration_s = 1.0;
  spec.change_time_s = 0.5;
  ASSERT_TRUE(s.configure(cfg).accepted());
  const auto r = s.start_run(spec);
  ASSERT_TRUE(r.accepted());
  const auto sum = s.summary(r.run_id(), 180s);
  ASSERT_TRUE(sum.has_value());
  ASSERT_EQ(nanomrac::dds::to_string(sum->end()), "completed") << sum->reason().to_string();
  // The last part closes after the linger (2 s): the recorder's status says when.
  const auto closed = recorder_status(s, 60s, [](const msg::RecorderStatus& x) {
    return x.open_files() == 0 && x.files_closed() >= 2;
  });
  ASSERT_TRUE(closed && closed->open_files() == 0 && closed->files_closed() >= 2)
      << "the run's parts did not close within 60 s: " << (closed ? closed->reason().to_string() : "no recorder status");
  std::vector<std::string> parts;
  for (const auto& e : fs::directory_iterator(dir)) parts.push_back(e.path().string());
  std::sort(parts.begin(), parts.end());
  ASSERT_GE(parts.size(), 2u) << "a lockstep second takes longer than 0.5 s of wall time";
  std::set<std::uint64_t> firsts;
  std::uint64_t blocks = 0;
  for (const auto& p : parts) {
    mcap::Reader rd(p);
    EXPECT_TRUE(rd.scan().has_summary) << p;
    rd.for_each_message([&](const mcap::MessageView& m) {
      msg::SampleBlock b;
      if (m.channel_id == 1 && nanomrac::dds::decode(m.data, m.size, b) && b.run_id() == r.run_id()) {
        ++blocks;
        firsts.insert(b.first_k());
      }
      return true;
    });
  }
  EXPECT_EQ(blocks, sum->blocks_published()) << "every block in exactly one part";
  EXPECT_EQ(firsts.size(), sum->blocks_published());
  EXPECT_NE(parts.back().find("-part"), std::string::npos);
  // A second recorder with a 1 MiB total limit on that directory (it holds more): no new file.
  k.rec->signal(SIGTERM);
  ASSERT_EQ(k.rec->wait(15s), 0);
  k.restart("recorder", {"--max-total-mb", "1"});  // into the stack's recordings, `dir`
  // Up: the new recorder's status (the old one's last said finalized).
  const auto up = recorder_status(s, 60s, [](const msg::RecorderStatus& x) { return x.state() == msg::STATE_INACTIVE; });
  ASSERT_TRUE(up && up->state() == msg::STATE_INACTIVE) << "the second recorder did not come up";
  const auto r2 = s.start_run(spec);
  ASSERT_TRUE(r2.accepted()) << r2.reason().to_string();
  ASSERT_TRUE(s.summary(r2.run_id(), 180s).has_value());
  const auto st = recorder_status(s, 10s, [](const msg::RecorderStatus& x) { return x.state() == msg::STATE_FAULT; });
  ASSERT_TRUE(st.has_value());
  EXPECT_EQ(st->state(), msg::STATE_FAULT);
  EXPECT_NE(st->error().to_string().find("total size limit"), std::string::npos) << st->error().to_string();
  EXPECT_TRUE(run_file(dir, r2.run_id(), false, 1s).empty()) << "nothing recorded beyond the limit";
  stop_stack(k);
}
