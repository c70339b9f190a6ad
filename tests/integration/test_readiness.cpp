// When a stack is up: what the services themselves say about it, which launchers and the
// tests' stacks wait on (events with deadlines, never a pause); `mrac stack` over it.
#include <chrono>
#include <csignal>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <memory>
#include <optional>
#include <set>
#include <sstream>
#include <string>
#include <thread>
#include <tuple>
#include <utility>
#include <vector>

#include <gtest/gtest.h>
#include <nlohmann/json.hpp>
#include <sys/wait.h>

#include "stack/registry.hpp"
#include "support/stage.hpp"

namespace nt = nanomrac::testing;
namespace msg = nanomrac::msg;
using namespace std::chrono_literals;

namespace {
// `mrac ctl wait` on the stage's domain with `extra` arguments, for at most `timeout_s`: its
// exit code and output. A wait that must fail is given 5 s; one that must succeed is given
// 60 s: its new participant authenticates with each service first (DDS Security), which took
// more than 5 s on a loaded CI machine.
std::pair<std::optional<int>, std::string> ctl_wait_on(nt::Stage& s, const char* log, int timeout_s,
                                                       std::vector<std::string> extra) {
  std::vector<std::string> args{"ctl", "--domain", std::to_string(s.domain()), "--timeout", std::to_string(timeout_s),
                                "wait"};
  args.insert(args.end(), extra.begin(), extra.end());
  nt::Process p(NANOMRAC_BIN_DIR "/mrac", args, s.env("mrac-test"), s.dir() + log);
  const auto rc = p.wait(120s);  // before the log is read (arguments have no order)
  return {rc, nt::read_file(s.dir() + log)};
}
}  // namespace

// LoopStatus.plant_matched: false while no mrac-plant runs (and `mrac ctl wait` says so and
// exits 5), true once one is on the loop's DAQ topics (and `mrac ctl wait` returns 0),
// false again after it left.
TEST(Readiness, TheLoopSaysWhenItHasItsPlant) {
  nt::Stage s(22);
  auto d = nt::Daemons::start(s, /*plant=*/false, 20s);
  const auto before = s.next_status(3, 20s);
  ASSERT_TRUE(before.has_value());
  EXPECT_FALSE(before->plant_matched());
  auto ctl_wait = [&](const char* log, int timeout_s) { return ctl_wait_on(s, log, timeout_s, {}); };
  const auto [rc, out] = ctl_wait("wait1.log", 5);
  EXPECT_EQ(rc, 5) << out;
  EXPECT_NE(out.find("fewer than 3 services"), std::string::npos) << out;
  d.restart("plant");
  EXPECT_TRUE(s.wait_status([](const msg::LoopStatus& x) { return x.plant_matched(); }, 60s))
      << "the loop never reported its plant";
  const auto [rc2, out2] = ctl_wait("wait2.log", 60);
  EXPECT_EQ(rc2, 0) << out2;
  EXPECT_NE(out2.find("the loop has its mrac-plant"), std::string::npos) << out2;
  d.plant->signal(SIGTERM);
  (void)d.plant->wait(15s);
  d.plant.reset();
  EXPECT_TRUE(s.wait_status([](const msg::LoopStatus& x) { return !x.plant_matched(); }, 60s))
      << "the loop still reports a plant that left";
  d.stop();
}


// LoopStatus.estimator_matched: false while no estimator runs (`mrac ctl wait --no-plant`
// says so and exits 5), true once one reads the loop's samples and writes its theta_c
// (`mrac ctl wait` returns 0), false again after it left.
TEST(Readiness, TheLoopSaysWhenItHasItsEstimator) {
  nt::Stage s(24);
  auto d = nt::Daemons::start(s, /*plant=*/true, 60s, /*estimator=*/false);
  const auto before = s.next_status(3, 20s);
  ASSERT_TRUE(before.has_value());
  EXPECT_FALSE(before->estimator_matched());
  auto ctl_wait = [&](const char* log, int timeout_s) { return ctl_wait_on(s, log, timeout_s, {"--services", "2"}); };
  const auto [rc, out] = ctl_wait("ewait1.log", 15);
  EXPECT_EQ(rc, 5) << out;
  EXPECT_NE(out.find("no estimator reading its samples and writing its theta_c"), std::string::npos) << out;
  EXPECT_EQ(out.find("no mrac-plant"), std::string::npos) << "the plant is there: " << out;
  d.start_estimator(s);  // the loop's status says it has it (else a failure that says what it saw)
  const auto [rc2, out2] = ctl_wait("ewait2.log", 60);
  EXPECT_EQ(rc2, 0) << out2;
  EXPECT_NE(out2.find("the loop has its estimator"), std::string::npos) << out2;
  d.est->signal(SIGTERM);
  (void)d.est->wait(15s);
  d.est.reset();
  EXPECT_TRUE(s.wait_status([](const msg::LoopStatus& x) { return !x.estimator_matched(); }, 60s))
      << "the loop still reports an estimator that left";
  d.stop(false);
}

namespace {
// Runs a shell command; its exit code and its output (stdout and stderr).
std::pair<int, std::string> sh(const std::string& cmd) {
  std::string out;
  FILE* p = ::popen((cmd + " 2>&1").c_str(), "r");
  char buf[4096];
  for (std::size_t n; (n = std::fread(buf, 1, sizeof buf, p)) > 0;) out.append(buf, n);
  const int st = ::pclose(p);
  return {WIFEXITED(st) ? WEXITSTATUS(st) : -1, out};
}
const std::string kMrac = NANOMRAC_BIN_DIR "/mrac";
}  // namespace

// `mrac stack`: up (secured, a leased domain) waits until the services say they are up;
// status names each service and whether it runs; a killed service shows; down stops the
// rest, leaves no process and frees the domain.
TEST(Stack, UpStatusDownLeaveNothingBehind) {
  const std::string dir = ::testing::TempDir() + "stack_" + std::to_string(::getpid());
  const std::string env = "NANOMRAC_DDS_PROFILES=" NANOMRAC_SOURCE_DIR "/deploy/dds/profiles.xml ";
  const auto [rc, out] = sh(env + kMrac + " stack up --dir " + dir + " --dds-pki " NANOMRAC_TEST_PKI " --timeout 120");
  ASSERT_EQ(rc, 0) << out;
  EXPECT_NE(out.find("(DDS Security)"), std::string::npos) << out;
  const auto [src, status] = sh(kMrac + " stack status --dir " + dir);
  EXPECT_EQ(src, 0) << status;
  const auto j = nlohmann::json::parse(status);
  ASSERT_EQ(j["services"].size(), 3u) << status;
  const int domain = j["domain"];
  EXPECT_TRUE(nanomrac::stack::DomainLease::held(domain)) << "the keeper holds the stack's domain";
  std::vector<int> pids;
  for (const auto& s : j["services"]) {
    EXPECT_TRUE(s["runs"].get<bool>()) << s.dump();
    pids.push_back(s["pid"]);
  }
  ::kill(pids[1], SIGKILL);  // the estimator: the keeper reaps it, status says so
  std::string last;
  EXPECT_TRUE(nanomrac::testing::eventually(
      "`mrac stack status` to show the killed estimator stopped (exit 1, \"runs\": false)", 10s,
      [&] {
        const auto [rc2, st2] = sh(kMrac + " stack status --dir " + dir);
        last = "exit " + std::to_string(rc2) + ": " + st2;
        return rc2 == 1 && st2.find("\"runs\": false") != std::string::npos;
      },
      [&] { return last; }));
  // Its exit code is the keeper's: 128 + SIGKILL.
  EXPECT_NE(last.find("\"exit\": 137"), std::string::npos) << last;
  // Started again by the keeper (its log appended), once: a second start is refused while it
  // runs; `mrac stack kill` ends it and returns once it is gone.
  const auto [s1, pid1] = sh(kMrac + " stack start estimator --dir " + dir);
  ASSERT_EQ(s1, 0) << pid1;
  const int again = std::stoi(pid1);
  EXPECT_NE(again, pids[1]);
  EXPECT_EQ(::kill(again, 0), 0) << "the estimator started again does not run";
  const auto [s2, twice] = sh(kMrac + " stack start estimator --dir " + dir);
  EXPECT_EQ(s2, 2) << twice;
  EXPECT_NE(twice.find("runs (pid " + std::to_string(again) + ")"), std::string::npos) << twice;
  const auto [s3, bad] = sh(kMrac + " stack start gateway --dir " + dir);
  EXPECT_EQ(s3, 2) << bad;
  EXPECT_NE(bad.find("no --tls-cert, --tls-key and --tokens"), std::string::npos) << bad;
  const auto [s4, unknown] = sh(kMrac + " stack start telescope --dir " + dir);
  EXPECT_EQ(s4, 2) << unknown;
  EXPECT_NE(unknown.find("unknown service 'telescope'"), std::string::npos) << unknown;
  // One more service: the recorder joins the stack (and is stopped with it).
  const auto [s5, rec] = sh(kMrac + " stack start recorder --dir " + dir);
  ASSERT_EQ(s5, 0) << rec;
  const int recorder = std::stoi(rec);
  pids.push_back(recorder);
  const auto [s6, four] = sh(kMrac + " stack status --dir " + dir);
  EXPECT_EQ(s6, 0) << "every service runs again: " << four;
  EXPECT_EQ(nlohmann::json::parse(four)["services"].size(), 4u) << four;
  const auto [k1, killed] = sh(kMrac + " stack kill estimator --dir " + dir + " --signal TERM");
  EXPECT_EQ(k1, 0) << killed;
  EXPECT_NE(::kill(again, 0), 0) << "mrac stack kill returned before the estimator was gone";
  EXPECT_EQ(nanomrac::stack::exit_code(dir, again), 0) << "a stopped estimator exits 0";
  pids.push_back(again);
  EXPECT_NE(nanomrac::testing::read_file(dir + "/logs/estimator.log").find("started again by mrac stack start"),
            std::string::npos);
  const auto [drc, down] = sh(kMrac + " stack down --dir " + dir);
  EXPECT_EQ(drc, 0) << down;
  EXPECT_NE(down.find("left=\n"), std::string::npos) << down;
  for (int pid : pids) EXPECT_NE(::kill(pid, 0), 0) << "pid " << pid << " still runs";
  EXPECT_EQ(nanomrac::stack::exit_code(dir, recorder), 0) << "the added recorder, stopped with the stack, exits 0";
  EXPECT_FALSE(nanomrac::stack::DomainLease::held(domain)) << "the domain was not freed";
  EXPECT_NE(sh(kMrac + " stack down --dir " + dir).first, 0) << "a second down finds nothing to stop";
}

namespace {
// The CPUs of a /proc status line's list ("0-2,5").
std::set<int> cpu_list(const std::string& text) {
  std::set<int> out;
  std::istringstream in(text);
  for (std::string part; std::getline(in, part, ',');) {
    const auto dash = part.find('-');
    const int a = std::stoi(part), b = dash == std::string::npos ? a : std::stoi(part.substr(dash + 1));
    for (int c = a; c <= b; ++c) out.insert(c);
  }
  return out;
}
// The CPUs thread `tid` of process `pid` may run on.
std::set<int> allowed(int pid, int tid) {
  std::ifstream f("/proc/" + std::to_string(pid) + "/task/" + std::to_string(tid) + "/status");
  for (std::string line; std::getline(f, line);)
    if (line.rfind("Cpus_allowed_list:", 0) == 0) return cpu_list(line.substr(line.find_first_not_of(" \t", 18)));
  return {};
}
std::vector<int> threads_of(int pid) {
  std::vector<int> out;
  std::error_code ec;
  for (const auto& e : std::filesystem::directory_iterator("/proc/" + std::to_string(pid) + "/task", ec))
    out.push_back(std::stoi(e.path().filename().string()));
  return out;
}
}  // namespace

// `mrac stack up --rt-cpu N`: the loop's RT thread alone on CPU N while it runs a realtime
// run, and every other thread of the stack — the loop's own others, the estimator's — on the
// other CPUs; a CPU the launcher may not use is refused, named.
TEST(Stack, TheLoopHasItsCpuAndTheRestTheOthers) {
  const auto cpus = nanomrac::stack::allowed_cpus();
  if (cpus.size() < 2) GTEST_SKIP() << "one CPU (" << cpus.size() << "): nothing to isolate";
  const int rt = cpus.back();
  std::set<int> others(cpus.begin(), cpus.end());
  others.erase(rt);
  const std::string dir = ::testing::TempDir() + "stack_cpu_" + std::to_string(::getpid());
  std::system(("mkdir -p " + dir).c_str());
  std::ofstream(dir + "/rt.yaml") << "experiment: {name: stationary-1, duration: 3}\n"
                                     "loop: {clock: realtime, daq: twin, rt: {lock_memory: false}}\n";
  auto [rc, out] = sh(kMrac + " stack up --dir " + dir + " --services estimator,loop --rt-cpu 9999 --no-wait");
  EXPECT_EQ(rc, 2) << out;
  EXPECT_NE(out.find("--rt-cpu 9999 is not one of this process's CPUs"), std::string::npos) << out;
  const std::string env = "NANOMRAC_DDS_PROFILES=" NANOMRAC_SOURCE_DIR "/deploy/dds/profiles.xml ";
  std::tie(rc, out) = sh(env + kMrac + " stack up --dir " + dir + " --services estimator,loop --config " + dir +
                         "/rt.yaml --rt-cpu " + std::to_string(rt) + " --arg loop:--run --no-wait");
  ASSERT_EQ(rc, 0) << out;
  int estimator = 0, loop = 0;
  for (const auto& [n, pid] : nanomrac::stack::stack_pids(dir)) (n == "loop" ? loop : estimator) = pid;
  ASSERT_GT(loop, 0);
  // The loop's RT thread, once its run started (the one-shot run of rt.yaml: 3 s).
  int rt_thread = 0;
  EXPECT_TRUE(nanomrac::testing::eventually(
      "a thread of mrac-loop on CPU " + std::to_string(rt) + " alone", 60s,
      [&] {
        for (int tid : threads_of(loop))
          if (allowed(loop, tid) == std::set<int>{rt}) rt_thread = tid;
        return rt_thread != 0;
      },
      [&] { return nanomrac::testing::read_file(dir + "/logs/loop.log"); }));
  for (int tid : threads_of(loop)) {
    if (tid != rt_thread) {
      EXPECT_EQ(allowed(loop, tid), others) << "mrac-loop's thread " << tid;
    }
  }
  for (int tid : threads_of(estimator)) EXPECT_EQ(allowed(estimator, tid), others) << "mrac-estimator's thread " << tid;
  const auto [drc, down] = sh(kMrac + " stack down --dir " + dir);
  EXPECT_EQ(drc, 0) << down;
}

// What does not come up is named: a bad service name (exit 2), and a service that exits at
// once on a bad configuration (exit 5, its name and its own message; nothing left running).
TEST(Stack, WhatDoesNotComeUpIsNamed) {
  const std::string dir = ::testing::TempDir() + "stack_bad_" + std::to_string(::getpid());
  auto [rc, out] = sh(kMrac + " stack up --dir " + dir + " --services plant,telescope");
  EXPECT_EQ(rc, 2) << out;
  EXPECT_NE(out.find("telescope"), std::string::npos) << out;
  std::tie(rc, out) = sh(kMrac + " stack up --dir " + dir + " --services plant --arg recorder:--no-sync");
  EXPECT_EQ(rc, 2) << out;
  EXPECT_NE(out.find("'recorder' is not one of --services"), std::string::npos) << out;
  std::tie(rc, out) = sh(kMrac + " stack up --dir " + dir + " --services plant --netns plant:nm-no-such-namespace");
  EXPECT_EQ(rc, 2) << out;
  EXPECT_NE(out.find("no network namespace 'nm-no-such-namespace'"), std::string::npos) << out;
  std::tie(rc, out) = sh(kMrac + " stack up --dir " + dir + " --services plant --wrap plant:");
  EXPECT_EQ(rc, 2) << out;
  EXPECT_NE(out.find("NAME:COMMAND"), std::string::npos) << out;
  // A compose stack: its files must exist, and what the compose file says is not given here.
  std::tie(rc, out) = sh(kMrac + " stack up --dir " + dir + " --compose " + dir + "/no-such-compose.yml");
  EXPECT_EQ(rc, 2) << out;
  EXPECT_NE(out.find("no-such-compose.yml': no such file"), std::string::npos) << out;
  std::tie(rc, out) = sh(kMrac + " stack up --dir " + dir + " --compose " NANOMRAC_SOURCE_DIR "/deploy/docker-compose.yml --services plant");
  EXPECT_EQ(rc, 2) << out;
  EXPECT_NE(out.find("--services with --compose"), std::string::npos) << out;
  std::tie(rc, out) = sh(kMrac + " stack up --dir " + dir + " --compose " NANOMRAC_SOURCE_DIR "/deploy/docker-compose.yml --project Lab.1");
  EXPECT_EQ(rc, 2) << out;
  EXPECT_NE(out.find("--project 'Lab.1'"), std::string::npos) << out;
  std::tie(rc, out) = sh(kMrac + " stack down --dir " + dir + " --volumes");
  EXPECT_EQ(rc, 2) << out;
  EXPECT_NE(out.find("--volumes: only for a compose stack"), std::string::npos) << out;
  std::tie(rc, out) = sh(kMrac + " stack kill loop --dir " + dir + " --signal HUP");
  EXPECT_NE(rc, 0) << out;
  EXPECT_NE(out.find("HUP"), std::string::npos) << out;
  std::system(("mkdir -p " + dir + " && printf 'loop: {clock: sometimes}\\n' > " + dir + "/bad.yaml").c_str());
  std::tie(rc, out) = sh(kMrac + " stack up --dir " + dir + " --config " + dir + "/bad.yaml --timeout 60");
  EXPECT_EQ(rc, 5) << out;
  EXPECT_NE(out.find("ended before the stack was up"), std::string::npos) << out;
  EXPECT_NE(out.find("loop.clock"), std::string::npos) << out;
  EXPECT_NE(sh(kMrac + " stack status --dir " + dir).first, 0) << "stopped again";
}
