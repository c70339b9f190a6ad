#pragma once
// A whole nanomrac stage for integration tests: mrac-plant, mrac-estimator and mrac-loop
// as real processes on loopback with a private DDS domain, a command client, and a
// listener thread that keeps every sample block and estimate by run id (checking the
// block sequence), the loop's latest status and every run summary. CpuLoad starts busy
// processes at normal priority for the life of the object (killed by pid).
#include <chrono>
#include <csignal>
#include <cstdio>
#include <condition_variable>
#include <cstdlib>
#include <fstream>
#include <map>
#include <memory>
#include <mutex>
#include <optional>
#include <string>
#include <thread>
#include <unistd.h>
#include <vector>

#include <gtest/gtest.h>

#include "config/service_config.hpp"
#include "dds/command_client.hpp"
#include "dds/convert.hpp"
#include "dds/dds.hpp"
#include "dds/security.hpp"
#include "idl/nanomracPubSubTypes.h"
#include "support/domain.hpp"
#include "support/process.hpp"
#include "support/wait.hpp"

namespace nanomrac::testing {

struct RunData {
  std::map<std::uint64_t, double> y;                    // k -> ADC sample
  std::map<std::uint64_t, std::array<double, 3>> theta;  // k -> estimate
  std::uint64_t blocks = 0, block_gaps = 0, next_block = 0, estimate_gaps = 0;
};

class CpuLoad {
 public:
  explicit CpuLoad(int n) {
    for (int i = 0; i < n; ++i)
      busy_.push_back(std::make_unique<Process>("/bin/sh", std::vector<std::string>{"-c", "while :; do :; done"},
                                                std::vector<std::string>{}, "/dev/null"));
  }

 private:
  std::vector<std::unique_ptr<Process>> busy_;
};

class Stage {
 public:
  /// offset: makes the domain and the folder unique per test. pki: a make_dds_pki.sh
  /// directory (default: the suite's, made at build time): the stage is secured, each service
  /// with its identity, the test's participant (and every one the test makes after) with the
  /// `test` identity — as the README's stack is. kOpen: an open domain on loopback, for the
  /// tests that play a forger or the plant from the test's own participant (on a secured
  /// domain access control refuses those writers; Security.* and Trust.* test that).
  /// NANOMRAC_TEST_DDS_OPEN=1 makes the default open too (to measure what security costs the
  /// suite, docs/benchmarks.md; never what CI runs).
  static constexpr const char* kOpen = "";
  static std::string default_pki() {
    const char* open = std::getenv("NANOMRAC_TEST_DDS_OPEN");
    return open && std::string(open) == "1" ? std::string() : std::string(NANOMRAC_TEST_PKI);
  }
  /// The domain and the folder of the stage with this offset (a test that must start its
  /// services before it has a participant of its own makes its Stage after them).
  static int domain_for(int offset) { return leased_domain(offset); }  // the machine's registry
  static std::string dir_for(int offset) {
    return ::testing::TempDir() + "nanomrac_it_" + std::to_string(::getpid()) + "_" + std::to_string(offset) + "/";
  }
  explicit Stage(int offset, std::string pki = default_pki())
      : domain_(domain_for(offset)),
        dir_(dir_for(offset)),
        pki_(secure(std::move(pki))),
        part_(domain_, "test-client"),
        client_(part_, "test-" + std::to_string(offset)) {
    std::system(("mkdir -p " + dir_).c_str());
    boot_ = dir_ + "boot.yaml";
    std::ofstream(boot_) << "dds: {domain: " << domain_ << "}\n";
    env_ = {"NANOMRAC_DDS_PROFILES=" NANOMRAC_SOURCE_DIR "/deploy/dds/profiles.xml"};
    listener_ = std::thread([this] { listen(); });
  }
  ~Stage() {
    stop_ = true;
    listener_.join();
  }

  int domain() const { return domain_; }
  bool secured() const { return !pki_.empty(); }
  const std::string& dir() const { return dir_; }
  dds::Participant& participant() { return part_; }
  dds::CommandClient& client() { return client_; }

  /// A service with the boot configuration (or `config`) and extra arguments.
  std::unique_ptr<Process> start(const char* name, std::vector<std::string> extra = {}, std::string config = {}) {
    std::vector<std::string> args{"--config", config.empty() ? boot_ : config};
    args.insert(args.end(), extra.begin(), extra.end());
    return std::make_unique<Process>(std::string(NANOMRAC_BIN_DIR "/") + name, args, env(name), dir_ + name + ".log");
  }
  /// The environment of service `name` (mrac-X): the DDS profiles, and its identity when secured.
  std::vector<std::string> env(const std::string& name) const {
    std::vector<std::string> e = env_;
    if (!pki_.empty()) e.push_back("NANOMRAC_DDS_SECURITY=" + pki_ + ":" + name.substr(5));  // mrac-X -> X
    return e;
  }
  std::string log(const char* name) const { return read_file(dir_ + name + ".log"); }
  /// A YAML file in the test's folder (the domain added).
  std::string file(const std::string& name, const std::string& yaml) const {
    std::ofstream(dir_ + name) << yaml << "dds: {domain: " << domain_ << "}\n";
    return dir_ + name;
  }

  msg::CommandReply call(msg::Command c, std::chrono::milliseconds timeout = std::chrono::seconds(20)) {
    auto r = client_.call(c, dds::responder_for(c.kind()), timeout);
    if (!r) throw std::runtime_error(std::string("no reply to ") + dds::to_string(c.kind()));
    return *r;
  }
  msg::CommandReply configure(const config::ServiceConfig& c) {
    msg::Command m = client_.make(msg::CMD_CONFIGURE);
    m.config(dds::to_msg(c));
    return call(m);
  }
  msg::CommandReply start_run(const loop::RunSpec& s) {
    msg::Command m = client_.make(msg::CMD_START_RUN);
    m.spec(dds::to_msg(s));
    return call(m);
  }
  msg::CommandReply simple(msg::CommandKind k) { return call(client_.make(k)); }

  std::optional<msg::RunSummary> summary(std::uint64_t run_id, std::chrono::milliseconds timeout) {
    std::unique_lock<std::mutex> lock(m_);
    cv_.wait_for(lock, timeout, [&] { return summaries_.count(run_id) > 0; });
    if (!summaries_.count(run_id)) return std::nullopt;
    return summaries_.at(run_id);
  }
  /// Waits until the listener saw every sample block of the run (the summary's count).
  RunData data(std::uint64_t run_id, std::uint64_t blocks, std::chrono::milliseconds timeout) {
    std::unique_lock<std::mutex> lock(m_);
    cv_.wait_for(lock, timeout, [&] { return runs_[run_id].blocks >= blocks; });
    return runs_[run_id];
  }
  std::optional<msg::LoopStatus> status() {
    std::lock_guard<std::mutex> lock(m_);
    return status_;
  }
  /// Waits for a loop status that satisfies `pred`.
  template <typename Pred>
  std::optional<msg::LoopStatus> wait_status(Pred pred, std::chrono::milliseconds timeout) {
    std::unique_lock<std::mutex> lock(m_);
    cv_.wait_for(lock, timeout, [&] { return status_ && pred(*status_); });
    if (status_ && pred(*status_)) return status_;
    return std::nullopt;
  }
  /// The n-th loop status received after this call (the loop publishes one every
  /// loop.status_period_ms): a state the loop reports after what the test did before the
  /// call, for n >= 2 (one may have been on its way). nullopt at the deadline.
  std::optional<msg::LoopStatus> next_status(int n, std::chrono::milliseconds timeout) {
    std::unique_lock<std::mutex> lock(m_);
    const std::uint64_t want = statuses_ + static_cast<std::uint64_t>(n);
    if (!cv_.wait_for(lock, timeout, [&] { return statuses_ >= want; })) return std::nullopt;
    return status_;
  }
  /// Pause the listener's reading (a lagging reader).
  void pause_listener(bool on) { paused_ = on; }

 private:
  void listen() {
    dds::Reader<msg::SampleBlock> blocks(part_, dds::topics::kSamples);
    dds::Reader<msg::Estimates> est(part_, dds::topics::kEstimates);
    dds::Reader<msg::LoopStatus> st(part_, dds::topics::kLoopStatus);
    dds::Reader<msg::RunSummary> sums(part_, dds::topics::kRunSummary);
    msg::SampleBlock b;
    msg::Estimates e;
    msg::LoopStatus s;
    msg::RunSummary r;
    while (!stop_) {
      if (paused_) {
        std::this_thread::sleep_for(std::chrono::milliseconds(5));  // the lagging reader: not taking
        continue;
      }
      bool any = false;
      for (int i = 0; i < 64 && blocks.take(b); ++i) {
        any = true;
        std::lock_guard<std::mutex> lock(m_);
        RunData& d = runs_[b.run_id()];
        if (b.block_seq() != d.next_block) ++d.block_gaps;
        d.next_block = b.block_seq() + 1;
        ++d.blocks;
        for (std::uint32_t j = 0; j < b.count(); ++j) d.y[b.first_k() + j] = b.y()[j];
      }
      while (est.take(e)) {
        any = true;
        std::lock_guard<std::mutex> lock(m_);
        RunData& d = runs_[e.run_id()];
        d.theta[e.k()] = {e.b0(), e.a1(), e.a0()};
        d.estimate_gaps = e.gaps();
      }
      while (st.take(s)) {
        any = true;
        std::lock_guard<std::mutex> lock(m_);
        status_ = s;
        ++statuses_;
      }
      while (sums.take(r)) {
        any = true;
        std::lock_guard<std::mutex> lock(m_);
        summaries_[r.run_id()] = r;
      }
      if (any) cv_.notify_all();
      else std::this_thread::sleep_for(std::chrono::milliseconds(1));  // the reader's idle turn (take polls)
    }
  }

  static std::string secure(std::string pki) {
    dds::set_security(pki.empty() ? dds::SecurityFiles{} : dds::security_from_dir(pki, "test"));
    return pki;
  }

  int domain_;
  std::string dir_;
  std::string pki_;
  std::string boot_;
  std::vector<std::string> env_;
  dds::Participant part_;
  dds::CommandClient client_;
  std::thread listener_;
  std::atomic<bool> stop_{false}, paused_{false};
  std::mutex m_;
  std::condition_variable cv_;
  std::map<std::uint64_t, RunData> runs_;
  std::map<std::uint64_t, msg::RunSummary> summaries_;
  std::optional<msg::LoopStatus> status_;
  std::uint64_t statuses_ = 0;  // loop statuses received
};

/// mrac-plant (unless `plant` is false), mrac-estimator (unless `estimator` is false) and
/// mrac-loop of a stage, started and awaited (their command readers matched; the loop's status
/// saying it has the estimator on its samples and theta_c and, with a plant, the plant on its
/// DAQ topics); stop() ends them with SIGTERM and, with check_exit, checks each exits 0 within
/// the stop deadline (secured stages do not: Fast DDS 2.9 with security can deadlock a stop
/// when peers leave together, which the services end with exit code 3 — docs/security.md).
struct Daemons {
  std::unique_ptr<Process> plant, est, loop;
  static Daemons start(Stage& s, bool plant = true, std::chrono::seconds wait = std::chrono::seconds(60),
                       bool estimator = true) {
    Daemons d;
    const int n = 1 + (plant ? 1 : 0) + (estimator ? 1 : 0);
    const auto up = [plant, estimator](const msg::LoopStatus& st) {
      return (!plant || st.plant_matched()) && (!estimator || st.estimator_matched());
    };
    // A secured stage whose services do not all answer within half the wait is started
    // again, at most twice: with DDS Security, Fast DDS 2.9 rarely leaves a pair of participants
    // that never start talking (docs/security.md; deploy/compose.sh up does the same) — two
    // services, or a service and this test's participant (a new participant of the service
    // means new handshakes with both). (A fresh loaded run here saw a loop and a plant not
    // paired twice in a row: at most three starts.)
    for (int attempt = 0; attempt < (s.secured() ? 3 : 1); ++attempt) {
      d = Daemons{};
      if (plant) d.plant = s.start("mrac-plant");
      if (estimator) d.est = s.start("mrac-estimator");
      d.loop = s.start("mrac-loop");
      // Up: every service answers commands, the loop has the estimator on its samples and
      // theta_c and, with a plant, the plant on its DAQ topics (each pair of participants
      // discovers the other on its own: the first says nothing of the loop and the plant or
      // the estimator; a run started before would wait for them).
      const auto deadline = std::chrono::steady_clock::now() + (s.secured() && attempt < 2 ? wait / 2 : wait);
      if (s.client().wait_for_services(n, left(deadline)) && s.wait_status(up, left(deadline))) return d;
      if (s.secured() && attempt < 2) {
        std::fprintf(stderr, "[test] the secured services did not all answer within %lld s: starting them again\n",
                     static_cast<long long>((wait / 2).count()));
        d.stop(false);
      }
    }
    ADD_FAILURE() << "the stage is not up after " << wait.count() << " s: " << n
                  << " services should answer commands" << (estimator ? ", the loop have its estimator" : "")
                  << (plant ? " and the plant on its DAQ topics" : "") << "; the loop's last status: " << seen(s);
    return d;
  }
  /// The estimator started (again, after one stopped) beside a running loop and awaited: the
  /// loop's status says it has it. Secured: started again at most twice, as in start().
  void start_estimator(Stage& s, std::chrono::seconds wait = std::chrono::seconds(60)) {
    for (int attempt = 0; attempt < (s.secured() ? 3 : 1); ++attempt) {
      est = s.start("mrac-estimator");
      const auto deadline = std::chrono::steady_clock::now() + (s.secured() && attempt < 2 ? wait / 2 : wait);
      if (s.wait_status([](const msg::LoopStatus& st) { return st.estimator_matched(); }, left(deadline))) return;
      if (s.secured() && attempt < 2) {
        std::fprintf(stderr, "[test] the loop has not its secured estimator within %lld s: starting it again\n",
                     static_cast<long long>((wait / 2).count()));
        est->signal(SIGTERM);
        (void)est->wait(std::chrono::seconds(15));
      }
    }
    ADD_FAILURE() << "the loop has no estimator " << wait.count() << " s after it was started; its last status: " << seen(s);
  }
  void stop(bool check_exit = true) {
    for (auto* p : {&loop, &est, &plant})
      if (*p) (*p)->signal(SIGTERM);
    for (auto* p : {&loop, &est, &plant})
      if (*p) {
        const auto rc = (*p)->wait(std::chrono::seconds(15));
        if (check_exit) {
          EXPECT_EQ(rc, 0);
        }
      }
  }

 private:
  static std::chrono::milliseconds left(std::chrono::steady_clock::time_point deadline) {
    return std::chrono::duration_cast<std::chrono::milliseconds>(deadline - std::chrono::steady_clock::now());
  }
  static std::string seen(Stage& s) {
    const auto st = s.status();
    if (!st) return "none";
    return std::string(dds::to_string(st->state())) + (st->plant_matched() ? ", plant matched" : ", no plant matched") +
           (st->estimator_matched() ? ", estimator matched" : ", no estimator matched");
  }
};

}  // namespace nanomrac::testing
