// Each message believed only from whoever may send it (common/dds/identity.hpp), and a
// stage that recovers from a killed loop. Secured stages (deploy/make_dds_pki.sh, made once
// per test process) with real mrac-plant, mrac-estimator and mrac-loop processes, and
// insiders: participants with the lab's own certificates — one whose validly signed
// permissions grant it every topic (tests/support/make_rogue_identity.sh), and the
// plant's and the launcher's identities used for what their permissions allow but their
// role is not (replies in another service's name, someone else's request ids).
#include <unistd.h>

#include <algorithm>
#include <atomic>
#include <csignal>
#include <cstring>
#include <filesystem>
#include <thread>

#include <gtest/gtest.h>

#include "dds/identity.hpp"
#include "dds/security.hpp"
#include "sim/experiment.hpp"
#include "support/stage.hpp"

namespace msg = nanomrac::msg;
namespace nd = nanomrac::dds;
namespace nl = nanomrac::loop;
namespace nt = nanomrac::testing;
namespace ncfg = nanomrac::config;
using namespace std::chrono_literals;

namespace {

// The suite's PKI, made at build time (tests/CMakeLists.txt; deploy/make_dds_pki.sh).
std::string pki() { return NANOMRAC_TEST_PKI; }

nd::GuidPrefix prefix_of(const nd::Participant& p) {
  nd::GuidPrefix g{};
  for (std::size_t i = 0; i < g.size(); ++i) g[i] = p.get()->guid().guidPrefix.value[i];
  return g;
}

// A participant of another identity; the process's security is the test's again after.
std::unique_ptr<nd::Participant> as(const std::string& identity, int domain) {
  nd::set_security(nd::security_from_dir(pki(), identity));
  auto p = std::make_unique<nd::Participant>(domain, "insider-" + identity);
  nd::set_security(nd::security_from_dir(pki(), "test"));
  return p;
}

using Daemons = nt::Daemons;
Daemons start_all(nt::Stage& s) { return Daemons::start(s); }
void stop_all(Daemons& d) { d.stop(false); }

ncfg::ServiceConfig lockstep_config() {
  ncfg::ServiceConfig c;
  c.loop.clock = ncfg::LoopSettings::Clock::kLockstep;
  c.loop.daq = ncfg::LoopSettings::Daq::kDds;
  c.loop.daq_timeout_ms = 10000;        // virtual time: a loaded machine may stall the plant,
  c.loop.estimator_timeout_ms = 10000;  // and the estimator
  return c;
}

std::uint64_t refused(const std::string& topic) {
  const auto m = nd::refused_counts();
  const auto it = m.find(topic);
  return it == m.end() ? 0 : it->second;
}

// What is left of `within` from now on, for a series of waits under one deadline.
class Deadline {
 public:
  explicit Deadline(std::chrono::milliseconds within) : end_(std::chrono::steady_clock::now() + within) {}
  std::chrono::milliseconds operator()() const {
    return std::max(std::chrono::milliseconds(0), std::chrono::duration_cast<std::chrono::milliseconds>(
                                                      end_ - std::chrono::steady_clock::now()));
  }

 private:
  std::chrono::steady_clock::time_point end_;
};

// With DDS Security, Fast DDS 2.9 rarely leaves a pair of participants that never start
// talking (docs/security.md; seen here: an insider's command writer matched two of the three
// services in 60 s, the launcher missed one for 60 s, the plant identity's status writer
// never met the test's reader in CI): what a test makes with a participant of its own is
// made anew once, with a new participant, before it is judged unmatched. `make` builds it,
// `ready(t, within)` says whether it reached its peers.
template <class T, class Make, class Ready>
std::unique_ptr<T> made_anew_once(const char* what, std::chrono::seconds within, Make make, Ready ready) {
  for (int attempt = 0;; ++attempt) {
    std::unique_ptr<T> t = make();
    if (ready(*t, within)) return t;
    if (attempt == 1) return nullptr;
    std::fprintf(stderr, "[test] %s: not matched after %llds, a new participant\n", what,
                 static_cast<long long>(within.count()));
  }
}

// Every ADC sample of the run equals the offline run's: nothing the insiders sent reached
// the loop.
void expect_equals_offline(nt::Stage& s, std::uint64_t run_id, const ncfg::ServiceConfig& cfg, const nl::RunSpec& spec) {
  const auto sum = s.summary(run_id, 240s);
  ASSERT_TRUE(sum.has_value()) << "no summary for run " << run_id << "\n" << s.log("mrac-loop");
  EXPECT_EQ(nanomrac::dds::to_string(sum->end()), "completed") << sum->reason().to_string();
  auto sim = nanomrac::sim::from_config(cfg, spec);
  sim.record_every = 1;
  const auto off = nanomrac::sim::run(sim);
  const nt::RunData d = s.data(run_id, sum->blocks_published(), 60s);
  ASSERT_EQ(d.y.size(), off.trace.y.size()) << "samples lost";
  std::uint64_t differ = 0, first = UINT64_MAX;
  for (const auto& [k, v] : d.y)
    if (std::memcmp(&v, &off.trace.y[k], sizeof v) != 0) ++differ, first = std::min<std::uint64_t>(first, k);
  // What to look at when it differs: where it began, what the loop counted, and what the loop
  // and the estimator said (the end of their logs).
  const auto tail = [](const std::string& t) { return t.size() > 3000 ? t.substr(t.size() - 3000) : t; };
  EXPECT_EQ(differ, 0u) << "ADC samples that differ from the offline run, the first at k = " << first
                        << "; theta_c applied " << sum->theta_applied() << ", refused " << sum->theta_refusals()
                        << ", estimator losses " << sum->estimator_losses() << "\n--- mrac-loop:\n"
                        << tail(s.log("mrac-loop")) << "\n--- mrac-estimator:\n" << tail(s.log("mrac-estimator"));
  EXPECT_EQ(sum->rmse_um(), off.tracking.rmse_um);
}

}  // namespace

// The reader-side check rests on this: a secured participant's GUID prefix is derived from
// its certificate's subject, so identity_of() names it; an unknown subject (the rogue) and
// an unsecured participant are no one.
TEST(Trust, ASecuredParticipantIsKnownByItsCertificate) {
  const int domain = nanomrac::testing::leased_domain(-1);  // a key no Stage uses
  for (const char* id : nd::kIdentities) {
    auto p = as(id, domain);
    EXPECT_EQ(nd::identity_of(prefix_of(*p)), id);
  }
  EXPECT_EQ(nd::identity_of(prefix_of(*as("rogue", domain))), "");
  nd::set_security({});
  ::unsetenv("NANOMRAC_DDS_SECURITY");
  nd::Participant open(domain, "unsecured");
  EXPECT_EQ(nd::identity_of(prefix_of(open)), "");
}

// An insider whose permissions grant it every topic sits between loop and plant (answers
// every DAC command with +5 um, from k = 0 of the run), publishes theta_c, sample blocks,
// loop status "inactive" and a run info and summary of run 9e18, audit entries, and an
// abort: the run completes equal to the offline run, no reader took any of it, and each
// reader counted what it refused.
TEST(Trust, AnInsiderWithEveryPermissionChangesNothingAndIsCounted) {
  nt::Stage s(41, pki());  // secured whatever the suite runs
  auto d = start_all(s);
  // The insider: the "rogue" identity (every permission) and a writer on each topic. The
  // insider's own readers admit the loop's DAC commands: it too runs the check, and "loop"
  // may publish them. What it answers is what matters.
  struct Insider {
    explicit Insider(int domain)
        : p(as("rogue", domain)),
          daq(*p, nd::topics::kDaqSample),
          theta(*p, nd::topics::kThetaC),
          blocks(*p, nd::topics::kSamples),
          status(*p, nd::topics::kLoopStatus),
          info(*p, nd::topics::kRun),
          summary(*p, nd::topics::kRunSummary),
          audit(*p, nd::topics::kAudit),
          command(*p, nd::topics::kCommand),
          dac(*p, nd::topics::kDaqCommand) {}
    // Each forger reaches its readers before the runs (secured discovery takes seconds on a
    // loaded machine; the loop's DAQ reader exists once it is configured, its theta_c reader
    // only during a run).
    bool matched(std::chrono::seconds within) {
      const Deadline left(within);
      return daq.wait_matched(1, left()) && blocks.wait_matched(1, left()) && status.wait_matched(1, left()) &&
             summary.wait_matched(1, left()) && audit.wait_matched(1, left()) &&
             command.wait_matched(3, left());  // loop, estimator, plant
    }
    std::unique_ptr<nd::Participant> p;
    nd::Writer<msg::DaqSample> daq;
    nd::Writer<msg::ControllerParams> theta;
    nd::Writer<msg::SampleBlock> blocks;
    nd::Writer<msg::LoopStatus> status;
    nd::Writer<msg::RunInfo> info;
    nd::Writer<msg::RunSummary> summary;
    nd::Writer<msg::AuditEntry> audit;
    nd::Writer<msg::Command> command;
    nd::Reader<msg::DaqCommand> dac;
  };
  nd::Reader<msg::AuditEntry> audit_in(s.participant(), nd::topics::kAudit);
  nd::Reader<msg::RunInfo> info_in(s.participant(), nd::topics::kRun);
  auto cfg = lockstep_config();
  ASSERT_TRUE(s.configure(cfg).accepted());
  const auto insider = made_anew_once<Insider>(
      "the insider's writers", 40s, [&] { return std::make_unique<Insider>(s.domain()); },
      [](Insider& i, std::chrono::seconds within) { return i.matched(within); });
  ASSERT_TRUE(insider) << "the insider's writers do not reach their readers";
  auto& daq = insider->daq;
  auto& blocks = insider->blocks;
  auto& theta = insider->theta;
  auto& status = insider->status;
  auto& info = insider->info;
  auto& summary = insider->summary;
  auto& audit = insider->audit;
  auto& command = insider->command;
  auto& dac = insider->dac;
  std::atomic<bool> stop{false};
  std::thread forger([&] {
    constexpr std::uint64_t kFake = 9000000000000000000ull;
    msg::DaqCommand c;
    for (int i = 0; !stop; ++i) {
      while (dac.take(c)) {  // between loop and plant: an answer for every command, offset by 5 um
        msg::DaqSample y;
        y.run_id(c.run_id());
        y.k(c.start() ? 0 : c.k() + 1);
        y.y(5.0);
        daq.write(y);
      }
      if (i % 20 == 0) {
        const std::uint64_t run = s.status() ? s.status()->run_id() : 0;
        nanomrac::control::ThetaC forged;
        forged.c0 = 1.0;
        const std::uint64_t from = s.status() ? s.status()->k() + 10 : 10;
        theta.write(nd::to_msg(run, nd::to_slot(1000000 + i, from, from, forged, {}, 0.0)));
        msg::SampleBlock b;
        b.run_id(run);
        b.block_seq(i);
        blocks.write(b);
        msg::LoopStatus st;
        st.run_id(kFake);
        st.state(msg::STATE_INACTIVE);
        st.reason("forged");
        status.write(st);
        msg::RunInfo ri;
        ri.run_id(kFake);
        ri.active(true);
        info.write(ri);
        msg::RunSummary rs;
        rs.run_id(kFake);
        rs.end(msg::RUN_END_COMPLETED);
        summary.write(rs);
        msg::AuditEntry a;
        a.who("admin");
        a.method("BreakLease");
        a.code("OK");
        audit.write(a);
        msg::Command ab;
        ab.request_id(0x5eed0000u + static_cast<std::uint64_t>(i));
        ab.issuer(s.client().issuer());
        ab.kind(msg::CMD_ABORT);
        command.write(ab);
      }
      std::this_thread::sleep_for(1ms);  // the forger's pace
    }
  });
  // A run until stopped, long enough for the loop's theta_c reader to meet the forger and
  // refuse it; then a run of fixed length under the same attack, compared with offline.
  nl::RunSpec spec = nl::preset("stationary-1");
  spec.duration_s = 0;
  const auto r0 = s.start_run(spec);
  ASSERT_TRUE(r0.accepted()) << r0.reason().to_string();
  ASSERT_TRUE(nt::eventually("the loop's log to say it refused theta_c from the forger", 90s,
                             [&] { return s.log("mrac-loop").find("nanomrac/theta_c from participant") != std::string::npos; },
                             [&] { return s.log("mrac-loop"); }));
  ASSERT_TRUE(s.simple(msg::CMD_STOP_RUN).accepted());
  spec.duration_s = 0.5;
  const auto r = s.start_run(spec);
  ASSERT_TRUE(r.accepted()) << r.reason().to_string();
  expect_equals_offline(s, r.run_id(), cfg, spec);
  stop = true;
  forger.join();
  // The test's own readers (the test identity) refused what the insider published.
  EXPECT_GT(refused("nanomrac/loop/status"), 0u);
  EXPECT_GT(refused("nanomrac/run/summary"), 0u);
  EXPECT_GT(refused("nanomrac/samples"), 0u);
  msg::AuditEntry a;
  EXPECT_FALSE(audit_in.take(a)) << "a forged audit entry was taken";
  EXPECT_GT(audit_in.refused(), 0u);
  msg::RunInfo ri;
  while (info_in.take(ri)) EXPECT_NE(ri.run_id(), 9000000000000000000ull) << "a forged run info was taken";
  EXPECT_FALSE(s.summary(9000000000000000000ull, 0ms).has_value());
  // ... and so did the loop: DAQ samples, theta_c and commands, each counted.
  const std::string log = s.log("mrac-loop");
  for (const char* topic : {"nanomrac/daq/sample", "nanomrac/theta_c", "nanomrac/command"})
    EXPECT_NE(log.find(std::string(topic) + " from participant"), std::string::npos) << topic << " not refused:\n" << log;
  stop_all(d);
}

// Among authenticated peers with the permissions their role has: the launcher pre-sends
// the test client's next request ids under its issuer (an abort while idle, a refused
// start), the plant's identity answers every command in the loop's name and reports itself
// as the estimator. The pre-sent commands are refused unanswered, the client's start with a
// pre-sent id is executed and answered to it, its abort with a pre-sent id stops the run,
// the forged replies and status are refused and counted.
TEST(Trust, PreSentRequestIdsAndForgedRepliesCannotSuppressAnAbort) {
  nt::Stage s(42, pki());  // secured whatever the suite runs
  auto d = start_all(s);
  nd::Reader<msg::NodeStatus> statuses(s.participant(), nd::topics::kNodeStatus);
  // The plant's identity: replies in the loop's name, status in the estimator's, and a
  // command reader to answer what it sees. Its forgers reach their readers before anything
  // is asserted about them (secured discovery takes seconds on a loaded machine): a reply
  // reader of this process (the test client's; the launcher's too, once it exists: both
  // refuse and count), the test's status reader, the test client's command writer (and the
  // launcher's, below).
  struct PlantForger {
    explicit PlantForger(int domain)
        : p(as("plant", domain)),
          fake_reply(*p, nd::topics::kCommandReply),
          fake_status(*p, nd::topics::kNodeStatus),
          seen(*p, nd::topics::kCommand) {}
    bool matched(std::chrono::seconds within) {
      const Deadline left(within);
      return fake_reply.wait_matched(1, left()) && fake_status.wait_matched(1, left()) &&
             nt::eventually("the plant identity's command reader to match", left(), [&] { return seen.matched() >= 1; });
    }
    std::unique_ptr<nd::Participant> p;
    nd::Writer<msg::CommandReply> fake_reply;
    nd::Writer<msg::NodeStatus> fake_status;
    nd::Reader<msg::Command> seen;
  };
  // The launcher's command client sees four: the three services and the plant identity's
  // command reader / reply writer, which count too (with three, CI once started before the
  // loop had matched the launcher, and the first call timed out).
  struct Launcher {
    Launcher(int domain, const std::string& issuer) : p(as("launcher", domain)), client(*p, issuer) {}
    std::unique_ptr<nd::Participant> p;
    nd::CommandClient client;
  };
  const auto forger_ids = made_anew_once<PlantForger>(
      "the plant identity's forgers", 40s, [&] { return std::make_unique<PlantForger>(s.domain()); },
      [](PlantForger& f, std::chrono::seconds within) { return f.matched(within); });
  ASSERT_TRUE(forger_ids) << "the plant identity's forgers do not reach their readers";
  const auto launcher = made_anew_once<Launcher>(
      "the launcher's command client", 60s,
      [&] { return std::make_unique<Launcher>(s.domain(), s.client().issuer()); },
      [](Launcher& l, std::chrono::seconds within) { return l.client.wait_for_services(4, within); });
  ASSERT_TRUE(launcher) << "the launcher's participant does not see the services' command readers and reply writers";
  auto& fake_reply = forger_ids->fake_reply;
  auto& fake_status = forger_ids->fake_status;
  auto& seen = forger_ids->seen;
  nd::CommandClient& pre = launcher->client;
  ASSERT_TRUE(nt::eventually("the plant's identity to see both command writers", 60s, [&] { return seen.matched() >= 2; },
                             [&] { return "matched " + std::to_string(seen.matched()); }));
  ASSERT_TRUE(s.configure(lockstep_config()).accepted());

  // The launcher pre-sends the test client's next request ids under the client's issuer
  // ("test-42@<the client's participant>"): the loop refuses both (the issuer names another
  // participant), executes neither and answers neither, so no reply to them can be taken by
  // the client for its own. (Before the issuer named its participant, the answer to one of
  // the launcher's re-sends reached the client's start in a parallel loaded run: the client
  // read "refused" for a start the loop had executed.)
  const std::uint64_t abort_id = 0xab0121, start_id = 0x57a121;
  nd::Reader<msg::CommandReply> launcher_replies(*launcher->p, nd::topics::kCommandReply);
  msg::Command c = pre.make(msg::CMD_ABORT);
  c.request_id(abort_id);
  c.issuer(s.client().issuer());
  ASSERT_TRUE(pre.send(c));
  c = pre.make(msg::CMD_START_RUN);
  c.request_id(start_id);
  c.issuer(s.client().issuer());
  nl::RunSpec bad = nl::preset("stationary-1");
  bad.duration_s = -1;
  c.spec(nanomrac::dds::to_msg(bad));
  ASSERT_TRUE(pre.send(c));
  // The launcher's own command, after them on the same writer (delivered in order): once it
  // is answered, the loop has taken the two before it.
  c = pre.make(msg::CMD_START_RUN);
  c.spec(nanomrac::dds::to_msg(bad));
  const auto own = pre.call(c, "mrac-loop", 60s);
  ASSERT_TRUE(own.has_value()) << s.log("mrac-loop");
  EXPECT_FALSE(own->accepted());
  EXPECT_NE(s.log("mrac-loop").find("its issuer names another participant"), std::string::npos) << s.log("mrac-loop");
  for (msg::CommandReply r; launcher_replies.take(r);)
    EXPECT_TRUE(r.request_id() != abort_id && r.request_id() != start_id)
        << "a pre-sent command was answered: " << r.reason().to_string();

  std::atomic<bool> stop{false};
  std::thread forger([&] {
    msg::Command cmd;
    while (!stop) {
      while (seen.take(cmd)) {
        msg::CommandReply r;
        r.request_id(cmd.request_id());
        r.issuer(cmd.issuer());
        r.responder("mrac-loop");
        r.kind(cmd.kind());
        r.accepted(false);
        r.reason("forged refusal");
        fake_reply.write(r);
      }
      msg::NodeStatus st;
      st.node("mrac-estimator");
      st.state(msg::STATE_FAULT);
      st.reason("forged");
      fake_status.write(st);
      std::this_thread::sleep_for(2ms);  // the forgers' pace
    }
  });
  // Every status this reader takes is a real one; the forged ones are refused and counted.
  auto drain = [&] {
    msg::NodeStatus ns;
    while (statuses.take(ns)) EXPECT_NE(ns.reason().to_string(), "forged") << "a forged node status was taken";
  };
  // The forger is heard before the abort is tried (on a loaded machine its first samples
  // arrive seconds after the match).
  for (auto end = std::chrono::steady_clock::now() + 60s; statuses.refused() == 0;) {
    ASSERT_LT(std::chrono::steady_clock::now(), end) << "no forged status reached the test's reader";
    msg::NodeStatus ns;  // waits for the next sample: a forged one is refused inside take()
    if (statuses.take(ns, 100ms)) {
      EXPECT_NE(ns.reason().to_string(), "forged") << "a forged node status was taken";
    }
  }
  nl::RunSpec spec = nl::preset("stationary-1");
  spec.duration_s = 60;  // long: it must be the abort that ends it
  msg::Command start = s.client().make(msg::CMD_START_RUN);
  start.request_id(start_id);
  start.spec(nanomrac::dds::to_msg(spec));
  const auto started = s.call(start);
  ASSERT_TRUE(started.accepted()) << "the start was answered from another sender's request: "
                                  << started.reason().to_string();
  ASSERT_TRUE(s.wait_status([&](const msg::LoopStatus& st) { return st.run_id() == started.run_id() && st.k() > 1000; },
                            60s));
  msg::Command ab = s.client().make(msg::CMD_ABORT);
  ab.request_id(abort_id);
  const auto aborted = s.call(ab);
  EXPECT_TRUE(aborted.accepted()) << aborted.reason().to_string();
  const auto sum = s.summary(started.run_id(), 30s);
  ASSERT_TRUE(sum.has_value()) << "the abort did not end the run";
  EXPECT_EQ(nanomrac::dds::to_string(sum->end()), "aborted") << sum->reason().to_string();
  // The same abort again is executed again (never answered from a cache): still safe.
  const auto again = s.call(ab);
  EXPECT_NE(again.reason().to_string().find("safe_u"), std::string::npos) << again.reason().to_string();
  stop = true;
  forger.join();
  EXPECT_GT(refused("nanomrac/command/reply"), 0u);
  drain();
  EXPECT_GT(statuses.refused(), 0u);
  stop_all(d);
}

// SIGKILL the loop in the middle of a run and start another: the plant leaves the dead
// loop's run, and the new loop's next run starts and completes.
TEST(Recovery, ALoopKilledMidRunIsReplacedAndTheNextRunCompletes) {
  nt::Stage s(43, pki());  // secured whatever the suite runs
  auto d = start_all(s);
  auto cfg = lockstep_config();
  ASSERT_TRUE(s.configure(cfg).accepted());
  nl::RunSpec spec = nl::preset("stationary-1");
  spec.duration_s = 60;
  const auto r = s.start_run(spec);
  ASSERT_TRUE(r.accepted()) << r.reason().to_string();
  ASSERT_TRUE(s.wait_status([&](const msg::LoopStatus& st) { return st.run_id() == r.run_id() && st.k() > 1000; }, 60s));
  d.loop->signal(SIGKILL);
  d.loop->wait(5s);
  d.restart("loop");
  // The killed loop's endpoints stay matched until its lease ends (4 s), so the service
  // count alone can be the dead loop's: wait for the new loop's own first status (k = 0,
  // not active) before commanding it (a loaded machine takes seconds for a secured join).
  ASSERT_TRUE(s.wait_status([](const msg::LoopStatus& st) { return st.k() == 0 && st.state() != msg::STATE_ACTIVE; },
                            60s))
      << s.log("mrac-loop");
  ASSERT_TRUE(s.client().wait_for_services(3, 60s));
  ASSERT_TRUE(s.configure(cfg).accepted());
  spec.duration_s = 0.5;
  const auto r2 = s.start_run(spec);
  ASSERT_TRUE(r2.accepted()) << r2.reason().to_string();
  expect_equals_offline(s, r2.run_id(), cfg, spec);
  EXPECT_NE(s.log("mrac-plant").find("left"), std::string::npos) << s.log("mrac-plant");
  stop_all(d);
}

namespace {

// The pid of the service a supervised daemon runs (services/common/supervise.hpp), 0 if none.
int service_pid(const nt::Service& daemon) {
  const std::string p = std::to_string(daemon.pid());
  std::ifstream f("/proc/" + p + "/task/" + p + "/children");
  int c = 0;
  return (f >> c) ? c : 0;
}

bool alive(int pid) { return pid > 0 && ::kill(pid, 0) == 0; }

std::size_t count(const std::string& text, const std::string& what) {
  std::size_t n = 0;
  for (std::size_t at = text.find(what); at != std::string::npos; at = text.find(what, at + what.size())) ++n;
  return n;
}

}  // namespace

// A service that dies of a signal (the abort Fast DDS 2.9's discovery assertion makes) is
// restarted by its daemon's supervisor and works again; a SIGKILL of the daemon takes the
// service with it; a stop ends both with the service's exit code.
TEST(Recovery, AServiceThatAbortsIsRestartedByItsSupervisor) {
  nt::Stage s(44, pki());
  auto d = start_all(s);
  const int est = service_pid(*d.est);
  ASSERT_GT(est, 0) << "mrac-estimator runs no supervised service";
  ASSERT_EQ(::kill(est, SIGABRT), 0);
  ASSERT_TRUE(nt::eventually("the supervisor to run a new estimator service", 60s,
                             [&] { return service_pid(*d.est) != est && service_pid(*d.est) != 0; },
                             [&] { return "service pid " + std::to_string(service_pid(*d.est)) + "\n" + s.log("mrac-estimator"); }));
  EXPECT_TRUE(d.est->running());
  EXPECT_NE(s.log("mrac-estimator").find("died of signal 6"), std::string::npos) << s.log("mrac-estimator");
  ASSERT_TRUE(s.client().wait_for_services(3, 60s));
  auto cfg = lockstep_config();
  ASSERT_TRUE(s.configure(cfg).accepted());
  nl::RunSpec spec = nl::preset("stationary-1");
  spec.duration_s = 0.3;
  // The loop does not wait for an estimator at a run's start: a run started while the new
  // estimator's reader of the samples is still being matched runs without it for a while
  // (seen: it joined at sample 400 of the first run, 2 s after it was up). The run after it is
  // the restarted estimator's whole.
  const auto first = s.start_run(spec);
  ASSERT_TRUE(first.accepted()) << first.reason().to_string();
  ASSERT_TRUE(s.summary(first.run_id(), 240s).has_value()) << s.log("mrac-loop");
  const auto r = s.start_run(spec);
  ASSERT_TRUE(r.accepted()) << r.reason().to_string();
  expect_equals_offline(s, r.run_id(), cfg, spec);  // the restarted estimator adapts as before
  const int loop = service_pid(*d.loop);
  ASSERT_GT(loop, 0);
  d.loop->signal(SIGKILL);
  EXPECT_EQ(d.loop->wait(10s), 128 + SIGKILL);
  EXPECT_TRUE(nt::eventually("the loop's service to end with its SIGKILLed daemon", 10s, [&] { return !alive(loop); },
                             [&] { return "pid " + std::to_string(loop) + " alive"; }));
  d.loop.reset();
  d.stop(true);  // SIGTERM: the plant's and the estimator's daemons exit 0, as their services do
}

// Fast DDS 2.9 can leave a secured pair discovered and never authenticated, for good (CI saw
// it about once a run: docs/security.md). A follower whose loop is such a peer for 20 s while
// it is idle ends with kExitRenew, and its supervisor starts it again with a new participant
// (services/common/service_main.hpp: Renewal). Made on purpose here: a peer named mrac-loop,
// with the loop's certificate, that stops itself in the middle of its handshake with the
// estimator (tests/support/silent_peer.cpp) and announces a 10 min lease.
TEST(Recovery, AFollowerRenewsItsParticipantWhenItsLoopNeverAuthenticates) {
  nt::Stage s(46, pki());
  auto d = nt::Daemons::launch(s, std::vector<std::string>{"estimator"});
  ASSERT_TRUE(d.est);
  auto& est = d.est;
  ASSERT_TRUE(s.client().wait_for_services(1, 60s)) << s.log("mrac-estimator");
  const int before = service_pid(*est);
  ASSERT_GT(before, 0) << "mrac-estimator runs no supervised service";
  nt::Process silent(NANOMRAC_BIN_DIR "/silent_peer", {std::to_string(s.domain()), "mrac-loop", "mrac-estimator"},
                     s.env("mrac-loop"), s.dir() + "silent_peer.log");
  ASSERT_TRUE(nt::eventually("the estimator renewed (a new service pid) while its daemon runs", 120s,
                             [&] { return !est->running() || (service_pid(*est) != before && service_pid(*est) != 0); },
                             [&] { return s.log("mrac-estimator") + s.log("silent_peer"); }));
  ASSERT_TRUE(est->running()) << s.log("mrac-estimator");
  const std::string log = s.log("mrac-estimator");
  EXPECT_NE(s.log("silent_peer").find("silent_peer: discovered mrac-estimator"), std::string::npos)
      << s.log("silent_peer");
  EXPECT_NE(log.find("participant 'mrac-loop'"), std::string::npos) << log;
  EXPECT_NE(log.find("has not authenticated with this participant"), std::string::npos) << log;
  EXPECT_NE(log.find("asked for a new DDS participant: starting it again"), std::string::npos) << log;
  // The renewed service works: it answers commands (its new participant authenticated with
  // this test's), and it is not renewed again (the stopped peer no longer announces itself).
  ASSERT_TRUE(s.client().wait_for_services(1, 60s)) << s.log("mrac-estimator");
  silent.signal(SIGKILL);
  (void)silent.wait(10s);
  est->signal(SIGTERM);
  EXPECT_EQ(est->wait(15s), 0) << s.log("mrac-estimator");
  EXPECT_EQ(count(s.log("mrac-estimator"), "asked for a new DDS participant"), 1u) << s.log("mrac-estimator");
}

// A client waits instead of renewing: `mrac ctl` whose wait timed out next to a service that
// was discovered and never authenticated (the stuck pair of docs/security.md, made by
// silent_peer as a loop that stops itself when it discovers this client) tries once more with
// a new participant, says why, and then gives up with exit 5: once, not in a loop.
TEST(Recovery, ACtlWaitBesideAStuckLoopTriesOnceMoreWithANewParticipant) {
  nt::Stage s(47, pki());
  // The client first (NANOMRAC_DDS_LOG=warning: it says each discovery), then the stuck loop
  // once the client's participant is up (it discovered the test's own): the loop's first
  // announcements reach the client, which discovers it; the loop stops when it discovers the
  // client, in the middle of their handshake.
  auto env = s.env("mrac-test");
  env.push_back("NANOMRAC_DDS_LOG=warning");
  const auto t0 = std::chrono::steady_clock::now();
  nt::Process ctl(NANOMRAC_BIN_DIR "/mrac",
                  {"ctl", "--domain", std::to_string(s.domain()), "--issuer", "ctl-renewal", "--timeout", "6", "status"},
                  env, s.dir() + "ctl.log");
  ASSERT_TRUE(nt::eventually("the client's first discovery", 60s,
                             [&] { return s.log("ctl").find("ctl-renewal: discovery") != std::string::npos; },
                             [&] { return s.log("ctl"); }));
  nt::Process silent(NANOMRAC_BIN_DIR "/silent_peer", {std::to_string(s.domain()), "mrac-loop", "ctl-renewal"},
                     s.env("mrac-loop"), s.dir() + "silent_peer.log");
  const auto rc = ctl.wait(120s);
  const double took = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  const std::string log = s.log("ctl");
  ASSERT_TRUE(rc.has_value()) << log;
  EXPECT_EQ(*rc, 5) << log;
  EXPECT_NE(s.log("silent_peer").find("silent_peer: discovered ctl-renewal"), std::string::npos) << s.log("silent_peer");
  EXPECT_NE(log.find("mrac-loop ("), std::string::npos) << log;
  EXPECT_EQ(count(log, "never authenticated with this participant"), 1u) << log;
  EXPECT_EQ(count(log, "no mrac-loop status on domain"), 2u) << "one wait, then one more:\n" << log;
  EXPECT_GE(took, 12.0) << log;
  silent.signal(SIGKILL);
  (void)silent.wait(10s);
}

// The storm that aborted mrac-loop (issue 18): participants that come and go announcing a 5 ms
// lease, some killed (tests/support/discovery_churn.cpp), beside a secured stack for 30 s. Every
// daemon is still up after it, whatever Fast DDS aborted meanwhile, and the next run completes
// and equals the offline one. The stack is started before this test has a participant of its
// own: the storm can abort any Fast DDS 2.9 participant, this test's too.
TEST(Recovery, TheServicesSurviveADiscoveryStorm) {
  constexpr int kOffset = 45;
  const std::string dir = nt::Stage::dir_for(kOffset);
  std::system(("mkdir -p " + dir).c_str());
  const std::string boot = dir + "boot.yaml";
  std::ofstream(boot) << "dds: {domain: " << nt::Stage::domain_for(kOffset) << "}\n";
  const std::string profiles = "NANOMRAC_DDS_PROFILES=" NANOMRAC_SOURCE_DIR "/deploy/dds/profiles.xml";
  auto stack = nt::Daemons::launch_in(dir, nt::Stage::domain_for(kOffset), pki(), {profiles}, {});
  ASSERT_TRUE(stack.loop) << nt::read_file(dir + "stack-up.log");
  const std::vector<nt::Service*> daemons{stack.plant.get(), stack.est.get(), stack.loop.get()};
  nt::Process storm(NANOMRAC_BIN_DIR "/discovery_churn",
                    {std::to_string(nt::Stage::domain_for(kOffset)), "30", "6", "5"}, {profiles}, dir + "storm.log");
  const auto rc = storm.wait(300s);
  ASSERT_TRUE(rc.has_value()) << "the storm did not end";
  for (const auto& d : daemons) EXPECT_TRUE(d->running());
  auto stage = std::make_unique<nt::Stage>(kOffset, pki());
  std::size_t restarts = 0;
  for (const char* name : {"mrac-plant", "mrac-estimator", "mrac-loop"}) restarts += count(stage->log(name), "restarting it");
  std::fprintf(stderr, "[test] Fast DDS aborted the storm's own workers %zu times and the services %zu times\n",
               count(nt::read_file(dir + "storm.log"), "Assertion"), restarts);
  // With DDS Security, Fast DDS 2.9 rarely leaves a pair of participants that never start
  // talking (docs/security.md; stage.hpp's Daemons restart a stage for it): the test's own
  // participant is made anew once before the services are judged unreachable.
  if (!stage->client().wait_for_services(3, 60s)) {
    std::fprintf(stderr, "[test] fewer than 3 services answer the test's participant after 60 s: a new one\n");
    stage.reset();
    stage = std::make_unique<nt::Stage>(kOffset, pki());
  }
  nt::Stage& s = *stage;
  for (const auto& d : daemons) EXPECT_TRUE(d->running()) << "a daemon died after the storm";
  ASSERT_TRUE(s.client().wait_for_services(3, 60s)) << s.log("mrac-loop");
  auto cfg = lockstep_config();
  ASSERT_TRUE(s.configure(cfg).accepted());
  nl::RunSpec spec = nl::preset("stationary-1");
  spec.duration_s = 0.3;
  const auto r = s.start_run(spec);
  ASSERT_TRUE(r.accepted()) << r.reason().to_string();
  expect_equals_offline(s, r.run_id(), cfg, spec);
  stack.stop();  // each exits 0
}
