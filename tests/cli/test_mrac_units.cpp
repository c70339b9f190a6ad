// The parts of `mrac` whose input needs a running stack, tested without one: the text
// views and exit codes of `mrac lab` on messages built here, and `mrac report` (the real
// binary) on a recording written here as mrac-recorder writes one.
#include <map>
#include <sstream>
#include <string>
#include <unistd.h>

#include <gtest/gtest.h>

#include "config/service_config.hpp"
#include "dds/convert.hpp"
#include "dds/json.hpp"
#include "dds/topics.hpp"
#include "lab_command.hpp"
#include "loop/run_spec.hpp"
#include "mcap/mcap.hpp"
#include "nanomrac/lab/v1/lab.pb.h"
#include "support/run_command.hpp"

namespace v1 = nanomrac::lab::v1;

namespace {
v1::ValidateConfigResponse validation(bool satisfied) {
  v1::ValidateConfigResponse r;
  auto* d = r.mutable_design();
  d->set_stable(true);
  d->set_s_bandwidth_hz(91.8);
  d->mutable_robustness()->set_margin(satisfied ? 0.9 : 1.28833);
  d->mutable_robustness()->set_satisfied(satisfied);
  return r;
}
}  // namespace

// A file whose design fails eq. (10) is valid but not fit to run: exit 6, not 0 (and not
// 2, which says the file itself is wrong).
TEST(MracLabUnits, ValidateExitsSixWhenEq10IsNotSatisfied) {
  std::ostringstream out;
  const auto bad = validation(false);
  nanomrac::cli::print_validation(out, "stage.yaml", bad);
  EXPECT_NE(out.str().find("NOT satisfied"), std::string::npos) << out.str();
  EXPECT_EQ(nanomrac::cli::validation_exit_code(bad), 6);
  EXPECT_EQ(nanomrac::cli::validation_exit_code(validation(true)), 0);
}

// The gateway sends 0, 0, 0 when the run has no estimate yet: say so, not "b0 0".
TEST(MracLabUnits, StatusWithoutAnEstimateSaysSo) {
  v1::StageStatus s;
  std::ostringstream none;
  nanomrac::cli::print_status(none, s);
  EXPECT_NE(none.str().find("estimate none yet"), std::string::npos) << none.str();
  EXPECT_EQ(none.str().find("b0 0,"), std::string::npos) << none.str();
  s.set_b0(2.1e6);
  s.set_a1(120);
  s.set_a0(2e7);
  std::ostringstream some;
  nanomrac::cli::print_status(some, s);
  EXPECT_NE(some.str().find("estimate b0 2.1e+06, a1 120, a0 2e+07"), std::string::npos) << some.str();
}

namespace {
namespace dds = nanomrac::dds;
namespace msg = nanomrac::msg;
namespace topics = nanomrac::dds::topics;

// A recording of run 7 as mrac-recorder writes one, for `mrac report`'s tests: a channel per
// topic, made with its first message (its schema empty: not this build's IDL), messages in
// the order written.
class RunRecording {
 public:
  RunRecording(const std::string& path, const nanomrac::loop::RunSpec& spec) : w_(path) {
    msg::RunInfo info;
    info.run_id(7);
    info.active(true);
    info.config(dds::to_msg(nanomrac::config::ServiceConfig{}));
    info.spec(dds::to_msg(spec));
    info.clock(nanomrac::msg::CLOCK_MODE_LOCKSTEP);
    put(topics::kRun, "nanomrac::msg::RunInfo", info);
  }
  template <typename M>
  void put(const topics::Topic& t, const char* type, const M& m) {
    auto it = channels_.find(t.name);
    if (it == channels_.end()) {
      const auto id = static_cast<std::uint16_t>(channels_.size() + 1);
      w_.add_schema({id, type, "omgidl", ""});
      w_.add_channel({id, id, t.name, "cdr", {}});
      it = channels_.emplace(t.name, id).first;
    }
    nanomrac::mcap::Message x;
    x.channel_id = it->second;
    x.sequence = ++seq_;
    x.log_time = x.publish_time = seq_;
    x.data = dds::encode(m);
    w_.write(x);
  }
  /// Sample block b: samples 200 b .. 200 b + 199.
  void block(std::uint64_t b) {
    msg::SampleBlock s;
    s.run_id(7);
    s.block_seq(b);
    s.first_k(200 * b);
    s.count(200);
    put(topics::kSamples, "nanomrac::msg::SampleBlock", s);
  }
  void close() { w_.close(); }

 private:
  nanomrac::mcap::Writer w_;
  std::map<std::string, std::uint16_t> channels_;
  std::uint32_t seq_ = 0;
};

// A run's recording: `blocks` sample blocks from k = 0 and (when summary_samples > 0) its
// summary saying how many samples the run had.
void write_run(const std::string& path, std::uint64_t blocks, std::uint64_t summary_samples) {
  nanomrac::loop::RunSpec spec = nanomrac::loop::preset("stationary-1");
  spec.duration_s = 0.015;
  RunRecording w(path, spec);
  for (std::uint64_t b = 0; b < blocks; ++b) w.block(b);
  if (summary_samples > 0) {
    msg::RunSummary sum;
    sum.run_id(7);
    sum.samples(summary_samples);
    sum.blocks_published((summary_samples + 199) / 200);
    w.put(topics::kRunSummary, "nanomrac::msg::RunSummary", sum);
  }
  w.close();
}
}  // namespace

// `mrac report` labels its truth as what mrac-plant recorded — Table I's nominal values of
// the twin's stage — and not as mrac sim's effective truth.
TEST(MracReportCli, TruthIsLabelledAsTheRecordedTableIValues) {
  const std::string path = ::testing::TempDir() + "mrac_report_" + std::to_string(::getpid()) + ".mcap";
  nanomrac::loop::RunSpec spec = nanomrac::loop::preset("payload-step");
  spec.duration_s = 0.01;  // 400 samples, the change at sample 200
  spec.change_time_s = 0.005;
  {
    RunRecording w(path, spec);
    for (std::uint64_t b = 0; b < 2; ++b) {
      w.block(b);
      msg::PlantTruth t;
      t.run_id(7);
      t.k(200 * b + 100);
      const auto& stage = b == 0 ? nanomrac::control::table1::kWithoutPayload : nanomrac::control::table1::kWithPayload;
      t.b0(stage.b0);
      t.a1(stage.a1);
      t.a0(stage.a0);
      w.put(topics::kPlantTruth, "nanomrac::msg::PlantTruth", t);
    }
    w.close();
  }
  const auto r = nanomrac::testing::run_command(std::string(MRAC_BIN) + " report " + path + " 2>&1");
  ASSERT_EQ(r.code, 0) << r.out;
  EXPECT_NE(r.out.find("Table I truth, before"), std::string::npos) << r.out;
  EXPECT_NE(r.out.find("Table I truth, after"), std::string::npos) << r.out;
  EXPECT_NE(r.out.find("without the hysteresis gain"), std::string::npos) << r.out;
  // Its schemas are empty, not this build's IDL: the report says that it may decode them
  // differently, naming the types.
  EXPECT_NE(r.out.find("was recorded with another idl/nanomrac.idl than this build's (nanomrac::msg::RunInfo"),
            std::string::npos)
      << r.out;
  const auto j = nanomrac::testing::run_command(std::string(MRAC_BIN) + " report " + path + " --json 2>&1");
  EXPECT_NE(j.out.find("\"truth_definition\""), std::string::npos) << j.out;
  std::remove(path.c_str());
}

// The samples of a recording end before its run did (the last blocks never reached the
// recorder): the report counts a gap, never a silently shorter run; a whole run has none.
TEST(MracReportCli, AMissingTailOfTheSamplesIsAGap) {
  const std::string path = ::testing::TempDir() + "mrac_tail_" + std::to_string(::getpid()) + ".mcap";
  write_run(path, 2, 600);  // 400 of the run's 600 samples recorded
  auto r = nanomrac::testing::run_command(std::string(MRAC_BIN) + " report " + path + " --json 2>/dev/null");
  EXPECT_NE(r.out.find("\"sample_gaps\": 1"), std::string::npos) << r.out;
  write_run(path, 3, 600);  // all of them
  r = nanomrac::testing::run_command(std::string(MRAC_BIN) + " report " + path + " --json 2>/dev/null");
  EXPECT_NE(r.out.find("\"sample_gaps\": 0"), std::string::npos) << r.out;
  std::remove(path.c_str());
}
