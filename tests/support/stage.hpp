#pragma once
// A whole nanomrac stage for integration tests: mrac-plant, mrac-estimator and mrac-loop
// as real processes on loopback with a private DDS domain (Daemons: a stack of the
// project's launcher, `mrac stack`), a command client, and a listener thread that keeps every sample block and estimate by run id (checking the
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
#include <utility>
#include <vector>

#include <gtest/gtest.h>

#include "config/service_config.hpp"
#include "dds/command_client.hpp"
#include "dds/convert.hpp"
#include "dds/dds.hpp"
#include "dds/security.hpp"
#include "idl/nanomracPubSubTypes.h"
#include "stack/launcher.hpp"
#include "support/domain.hpp"
#include "support/process.hpp"
#include "support/wait.hpp"

namespace nanomrac::testing {

struct RunData {
  std::map<std::uint64_t, double> y;                    // k -> ADC sample (axis x)
  std::map<std::uint64_t, double> u;                    // k -> the DAC's value (axis x)
  std::map<std::uint64_t, std::array<double, 3>> theta;  // k -> estimate (axis x)
  std::uint64_t blocks = 0, block_gaps = 0, estimate_gaps = 0;  // blocks: every axis's
  std::array<std::uint64_t, 3> next_block{};            // per axis (each has its own sequence)
  // A raster's other axes (SampleBlock.axis, ControllerParams.axis 1, 2): k -> y, estimate.
  std::array<std::map<std::uint64_t, double>, 2> y_more;
  std::array<std::map<std::uint64_t, std::array<double, 3>>, 2> theta_more;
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
  const std::string& pki() const { return pki_; }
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
  /// The log of program `name`: of the stage's stack for a service mrac-X (Daemons:
  /// stack/logs/X.log), and of what the test started itself (Stage::start, NAME.log).
  std::string log(const char* name) const {
    const std::string n(name);
    const std::string stacked = n.rfind("mrac-", 0) == 0 ? read_file(dir_ + "stack/logs/" + n.substr(5) + ".log") : "";
    return stacked + read_file(dir_ + n + ".log");
  }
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
    dds::Reader<msg::ControllerParams> est(part_, dds::topics::kThetaC);
    dds::Reader<msg::LoopStatus> st(part_, dds::topics::kLoopStatus);
    dds::Reader<msg::RunSummary> sums(part_, dds::topics::kRunSummary);
    msg::SampleBlock b;
    msg::ControllerParams e;
    eprosima::fastdds::dds::SampleInfo info;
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
        const std::uint32_t a = std::min<std::uint32_t>(b.axis(), 2);
        if (b.block_seq() != d.next_block[a]) ++d.block_gaps;
        d.next_block[a] = b.block_seq() + 1;
        ++d.blocks;
        auto& y = a == 0 ? d.y : d.y_more[a - 1];
        for (std::uint32_t j = 0; j < b.count(); ++j) y[b.first_k() + j] = b.y()[j];
        if (a == 0)
          for (std::uint32_t j = 0; j < b.count(); ++j) d.u[b.first_k() + j] = b.u()[j];
      }
      while (est.take(e, info)) {
        any = true;
        // What the test itself sends on the topic (a forger of this participant) is not the
        // estimator's.
        if (dds::participant_of(dds::writer_id(info)) == part_.id()) continue;
        std::lock_guard<std::mutex> lock(m_);
        RunData& d = runs_[e.run_id()];
        const std::uint32_t a = std::min<std::uint32_t>(e.axis(), 2);
        auto& theta = a == 0 ? d.theta : d.theta_more[a - 1];
        for (std::size_t i = 0; i < dds::slot_count(e); ++i) {
          const msg::ThetaSlot& x = e.slots()[i];
          theta[x.k()] = {x.b0(), x.a1(), x.a0()};
        }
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

/// One service of a stack the launcher started (common/stack/launcher.hpp): signalled by its
/// pid, its exit code the keeper's (it reaps it).
class Service {
 public:
  Service(std::string dir, std::string name, int pid) : dir_(std::move(dir)), name_(std::move(name)), pid_(pid) {}
  int pid() const { return pid_; }
  const std::string& name() const { return name_; }
  void signal(int sig) const { ::kill(pid_, sig); }
  /// Its exit code (128 + the signal that ended it) once the keeper reaped it; nullopt at the
  /// deadline (as Process::wait).
  std::optional<int> wait(std::chrono::milliseconds timeout) const {
    int code = -1;
    const bool ended = eventually("mrac-" + name_ + " (pid " + std::to_string(pid_) + ") to end", timeout, [&] {
      code = stack::exit_code(dir_, pid_);
      return code >= 0;
    });
    return ended ? std::optional<int>(code) : std::nullopt;
  }
  bool running() const { return stack::exit_code(dir_, pid_) < 0 && stack::process_alive(pid_); }

 private:
  std::string dir_, name_;
  int pid_;
};

/// A stage's services as one stack, started by the project's one launcher (`mrac stack up`,
/// its keeper in `dir`: common/stack/launcher.hpp), on the stage's domain, with its boot
/// configuration, DDS profiles and (secured) each service's identity. start() also awaits
/// them: their command readers matched; the loop's status saying it has the estimator on its
/// samples and theta_c and, with a plant, the plant on its DAQ topics. stop() is `mrac stack
/// down` (SIGTERM in reverse start order, SIGKILL after 15 s, nothing left) and, with
/// check_exit, checks each service exited 0 (secured stages do not: Fast DDS 2.9 with security
/// can deadlock a stop when peers leave together, which the services end with exit code 3 —
/// docs/security.md). The destructor stops what a failed test left running.
struct Daemons {
  struct Options {
    std::vector<std::string> services{"plant", "estimator", "loop"};  // start order
    std::vector<std::string> args;  // "NAME:ARG": one more argument of a service (mrac stack up --arg)
    std::vector<std::string> wrap;  // "NAME:CMD ...": a service under a wrapper (--wrap)
    std::string recordings;         // the recorder's directory (--recordings; "" the stack's folder's)
  };
  std::string dir;  // the stack's folder ("" none)
  std::unique_ptr<Service> plant, est, loop, rec;

  Daemons() = default;
  Daemons(Daemons&& o) noexcept { *this = std::move(o); }
  Daemons& operator=(Daemons&& o) noexcept {
    if (this != &o) {
      halt();
      dir = std::exchange(o.dir, std::string());
      plant = std::move(o.plant), est = std::move(o.est), loop = std::move(o.loop), rec = std::move(o.rec);
    }
    return *this;
  }
  ~Daemons() { halt(); }

  /// `services` of the stage `s` (start order), started (`mrac stack up --no-wait`), not awaited.
  static Daemons launch(Stage& s, std::vector<std::string> services) {
    Options o;
    o.services = std::move(services);
    return launch(s, o);
  }
  /// The services of `o` of the stage `s`, started, not awaited.
  static Daemons launch(Stage& s, const Options& o) {
    return launch_in(s.dir(), s.domain(), s.pki(), s.env("mrac-test"), o);
  }
  /// As launch(), for a stage whose Stage (its participant) is made after: its folder
  /// (Stage::dir_for, holding boot.yaml), domain, PKI ("" open) and the services' environment.
  static Daemons launch_in(const std::string& stage_dir, int domain, const std::string& pki,
                           const std::vector<std::string>& env, const Options& o) {
    Daemons d;
    std::string names;
    for (const auto& n : o.services) names += (names.empty() ? "" : ",") + n;
    std::vector<std::string> a{"stack", "up", "--no-wait", "--dir", stage_dir + "stack", "--domain", std::to_string(domain),
                               "--config", stage_dir + "boot.yaml", "--services", names};
    if (!pki.empty()) a.insert(a.end(), {"--dds-pki", pki});
    for (const auto& x : o.args) a.insert(a.end(), {"--arg", x});
    for (const auto& x : o.wrap) a.insert(a.end(), {"--wrap", x});
    if (!o.recordings.empty()) a.insert(a.end(), {"--recordings", o.recordings});
    Process up(NANOMRAC_BIN_DIR "/mrac", a, env, stage_dir + "stack-up.log");
    const auto rc = up.wait(std::chrono::seconds(60));
    if (rc != 0) {
      ADD_FAILURE() << "mrac stack up: " << (rc ? "exit " + std::to_string(*rc) : std::string("no end in 60 s")) << ": "
                    << read_file(stage_dir + "stack-up.log");
      return d;
    }
    d.dir = stage_dir + "stack";
    for (const auto& [n, pid] : stack::stack_pids(d.dir)) d.handle(n) = std::make_unique<Service>(d.dir, n, pid);
    return d;
  }

  /// mrac-plant (unless `plant` is false), mrac-estimator (unless `estimator` is false) and
  /// mrac-loop, started and awaited (above).
  static Daemons start(Stage& s, bool plant = true, std::chrono::seconds wait = std::chrono::seconds(60),
                       bool estimator = true) {
    Options o;
    o.services.clear();
    if (plant) o.services.push_back("plant");
    if (estimator) o.services.push_back("estimator");
    o.services.push_back("loop");
    Daemons d;
    const int n = static_cast<int>(o.services.size());
    const auto up = [plant, estimator](const msg::LoopStatus& st) {
      return (!plant || st.plant_matched()) && (!estimator || st.estimator_matched());
    };
    // A secured stage whose services do not all answer within half the wait is started
    // again, at most twice: with DDS Security, Fast DDS 2.9 rarely leaves a pair of participants
    // that never start talking (docs/security.md; mrac stack up does the same) — two
    // services, or a service and this test's participant (a new participant of the service
    // means new handshakes with both). (A fresh loaded run here saw a loop and a plant not
    // paired twice in a row: at most three starts.)
    for (int attempt = 0; attempt < (s.secured() ? 3 : 1); ++attempt) {
      d = launch(s, o);
      if (d.dir.empty() || !d.loop) return d;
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

  /// Service `name` (plant, estimator, recorder, loop) started by the stack's keeper: again
  /// (after it ended), or one more service of the stack; `args` ("NAME:ARG") instead of the
  /// stack's own, `config` instead of the boot configuration. Its handle replaces the old.
  Service& restart(const std::string& name, const std::vector<std::string>& args = {}, const std::string& config = {}) {
    // One that ended is the keeper's to reap before it starts another (milliseconds).
    if (auto& h = handle(name); h && !stack::process_alive(h->pid())) (void)h->wait(std::chrono::seconds(10));
    std::vector<std::string> a;
    for (const auto& x : args) a.push_back(name + ":" + x);
    const int pid = stack::start_service(dir, name, a, std::string(), 30.0, config);
    handle(name) = std::make_unique<Service>(dir, name, pid);
    return *handle(name);
  }

  /// The estimator started again (after one stopped) beside a running loop and awaited: the
  /// loop's status says it has it. Secured: started again at most twice, as in start().
  void start_estimator(Stage& s, std::chrono::seconds wait = std::chrono::seconds(60)) {
    for (int attempt = 0; attempt < (s.secured() ? 3 : 1); ++attempt) {
      restart("estimator");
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

  /// mrac stack down; with check_exit, each service that ran until then exited 0.
  void stop(bool check_exit = true) {
    if (dir.empty()) return;
    std::vector<Service*> ran;
    for (auto* p : {&loop, &est, &plant, &rec})
      if (*p && (*p)->running()) ran.push_back(p->get());
    std::string report;
    try {
      report = stack::stop_stack(dir, 60.0);
    } catch (const std::runtime_error& e) {
      ADD_FAILURE() << "mrac stack down: " << e.what();
    }
    if (check_exit) {
      EXPECT_NE(report.find("left=\n"), std::string::npos) << report;
      EXPECT_NE(report.find("killed=\n"), std::string::npos) << "killed after the stop deadline: " << report;
      for (auto* p : ran) EXPECT_EQ(stack::exit_code(dir, p->pid()), 0) << "mrac-" << p->name();
    }
    dir.clear();
  }

 private:
  std::unique_ptr<Service>& handle(const std::string& name) {
    return name == "plant" ? plant : name == "estimator" ? est : name == "loop" ? loop : rec;
  }
  void halt() {
    if (!dir.empty() && stack::keeper_of(dir)) {
      try {
        (void)stack::stop_stack(dir, 60.0);
      } catch (const std::runtime_error&) {
      }
    }
    dir.clear();
  }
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
