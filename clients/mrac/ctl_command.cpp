#include "ctl_command.hpp"

#include <algorithm>
#include <chrono>
#include <functional>
#include <memory>
#include <optional>
#include <thread>

#include <nlohmann/json.hpp>

#include "config/service_config.hpp"
#include "dds/command_client.hpp"
#include "dds/convert.hpp"
#include "design_config.hpp"
#include "readiness.hpp"

namespace nanomrac::cli {

namespace {
using nlohmann::json;
using namespace std::chrono;

json reply_json(const msg::CommandReply& r) {
  return {{"request_id", r.request_id()}, {"responder", r.responder().to_string()},
          {"command", dds::to_string(r.kind())}, {"accepted", r.accepted()}, {"reason", r.reason().to_string()},
          {"state", dds::to_string(r.state())}, {"run_id", r.run_id()}, {"config_id", r.config_id()}};
}

loop::RunSpec run_spec(const CtlCommand& c) {
  loop::RunSpec s = c.config.empty() ? loop::RunSpec{} : config::load_service_config(c.config).run;
  if (!c.experiment.empty()) s = loop::preset(c.experiment);
  if (c.duration >= 0.0) s.duration_s = c.duration;
  if (c.frozen) s.adapt = false;
  if (!c.clock.empty()) s.clock = config::parse_clock(c.clock);
  return s;
}
}  // namespace

void add_ctl_command(CLI::App& app, CtlCommand& c) {
  CLI::App* s = app.add_subcommand("ctl", "drive the services over DDS (commands and replies)");
  c.sub = s;
  s->require_subcommand(1);
  s->add_option("--domain", c.domain, "DDS domain id (default: $NANOMRAC_DOMAIN, 0)");
  s->add_option("--timeout", c.timeout_s, "seconds to wait for the services and each reply")->capture_default_str();
  s->add_option("--issuer", c.issuer, "who is asking (in replies and logs)")->capture_default_str();
  c.configure = s->add_subcommand("configure", "apply the configuration of a YAML file (state -> inactive)");
  c.configure->add_option("--config", c.config, "YAML configuration")->required();
  auto spec_opts = [&](CLI::App* a) {
    a->add_option("--config", c.config, "YAML: its experiment section is the run spec");
    a->add_option("--experiment", c.experiment, "preset: payload-step | stationary-1 | stationary-2 | stationary-3");
    a->add_option("--duration", c.duration, "seconds (0: until stopped)");
    a->add_option("--clock", c.clock, "realtime | lockstep | freerun (default: the configured one)");
    a->add_flag("--frozen", c.frozen, "adaptation frozen at the initial estimate");
  };
  c.start = s->add_subcommand("start", "start a run (state -> active)");
  spec_opts(c.start);
  c.stop = s->add_subcommand("stop", "stop the run in progress (DAC to safe_u)");
  c.abort = s->add_subcommand("abort", "DAC to safe_u now; an active run ends in fault");
  c.clear = s->add_subcommand("clear-fault", "fault -> inactive");
  c.payload = s->add_subcommand("payload", "the twin's payload on or off");
  c.payload->add_option("state", c.on_off, "on | off")->required()->check(CLI::IsMember({"on", "off"}));
  c.payload->add_option("--at", c.at_k, "sample index (0: at once)");
  c.freeze = s->add_subcommand("freeze", "freeze the adaptation (estimator)");
  c.resume = s->add_subcommand("resume", "resume the adaptation (estimator)");
  c.reset = s->add_subcommand("reset-estimator", "back to the run's initial estimate (estimator)");
  c.status = s->add_subcommand("status", "print the loop's status");
  c.status->add_flag("--follow", c.follow,
                     "print every status as it comes, one JSON object per line, until interrupted (exit 5 when "
                     "none comes for --timeout)");
  c.audit = s->add_subcommand("audit",
                              "print the gateway's audit trail (the last 256 entries), one JSON object per line: "
                              "what arrives within --timeout after the gateway's writer matched");
  CLI::App* rec = s->add_subcommand("record", "mrac-recorder's manual recordings (every topic, across runs)");
  rec->require_subcommand(1);
  c.record_start = rec->add_subcommand("start", "start a manual recording");
  c.record_start->add_option("--label", c.label, "its name: [A-Za-z0-9_-], the file is LABEL-<UTC>.mcap (default: manual)");
  c.record_stop = rec->add_subcommand("stop", "stop manual recordings");
  c.record_stop->add_option("--label", c.label, "that one (default: every manual recording)");
  c.run = s->add_subcommand("run", "configure, start, wait for the run's end, print its summary");
  spec_opts(c.run);
  c.run->add_flag("--json", c.json, "print the summary as JSON");
  c.run->add_option("--services", c.services, "services to wait for (default: loop, estimator, plant if daq: dds)");
  c.wait = s->add_subcommand("wait", "wait until the services answer commands and the loop has a mrac-plant on its "
                                     "DAQ topics and an estimator on its samples and theta_c (what a run needs); exit 5 "
                                     "at the timeout, saying what was seen");
  c.wait->add_option("--services", c.services,
                     "services to wait for (default: 3, one fewer for each of --no-plant, --no-estimator)");
  c.wait->add_flag("--no-plant", c.no_plant, "no mrac-plant (the loop's in-process twin, daq: twin)");
  c.wait->add_flag("--no-estimator", c.no_estimator, "no estimator (a run on its initial theta_c)");
  c.wait->add_flag("--recorder", c.recorder,
                   "a mrac-recorder too (one more service): it reads the loop's and the estimator's writers");
}

namespace {

/// `mrac ctl status`: the loop's status as JSON (5: none within the timeout); with --follow,
/// each status as it comes, one compact JSON object per line, until none comes for the
/// timeout (5) or the output is closed. `printed`: whether anything was printed.
int print_status(CtlCommand& c, dds::Participant& part, milliseconds timeout, std::ostream& out, std::ostream& err,
                 bool& printed) {
  dds::Reader<msg::LoopStatus> st(part, dds::topics::kLoopStatus);
  msg::LoopStatus s;
  for (;;) {
    if (!st.take(s, duration_cast<microseconds>(timeout))) {
      err << "mrac ctl: no mrac-loop status on domain " << part.domain() << " within " << c.timeout_s << " s"
          << (printed ? " (after the last one)" : "") << "\n";
      return 5;
    }
    const json j{{"state", dds::to_string(s.state())}, {"reason", s.reason().to_string()}, {"run_id", s.run_id()},
                 {"config_id", s.config_id()}, {"k", s.k()}, {"theta_sequence", s.theta_sequence()},
                 {"theta_refusals", s.theta_refusals()}, {"ring_drops", s.ring_drops()},
                 {"blocks_published", s.blocks_published()}, {"estimator_alive", s.estimator_alive()},
                 {"plant_matched", s.plant_matched()}, {"estimator_matched", s.estimator_matched()},
                 {"rmse_um", s.rmse_um()}, {"max_err_um", s.max_err_um()}, {"overruns", s.overruns()}};
    printed = true;
    if (!c.follow) {
      out << j.dump(2) << "\n";
      return 0;
    }
    out << j.dump() << std::endl;  // flushed: a reader of the pipe acts on each line
    if (!out) return 0;           // the reader went away
  }
}

/// `mrac ctl audit`: the gateway's audit trail, one JSON object per line.
int print_audit(dds::Participant& part, milliseconds timeout, std::ostream& err, std::ostream& out) {
  // Transient-local: what the gateway kept arrives soon after matching; read for the
  // timeout after the gateway's writer matched (there is no end marker). Matching a secured
  // writer takes its own handshake first, which on a loaded machine took longer than a short
  // timeout: the window does not start before it (at most 60 s more).
  dds::Reader<msg::AuditEntry> rd(part, dds::topics::kAudit);
  using Clock = std::chrono::steady_clock;
  const auto match_by = Clock::now() + timeout + std::chrono::seconds(60);
  while (rd.matched() == 0) {
    if (Clock::now() > match_by) {
      err << "mrac ctl: no audit writer (mrac-gateway) on domain " << part.domain() << " within "
          << std::chrono::duration_cast<std::chrono::seconds>(timeout).count() + 60 << " s\n";
      return 5;
    }
    std::this_thread::sleep_for(milliseconds(20));
  }
  const auto end = Clock::now() + timeout;
  msg::AuditEntry e;
  while (Clock::now() < end) {
    if (!rd.take(e, microseconds(50000))) continue;
    out << json{{"time_unix_ns", e.time_unix_ns()}, {"who", e.who().to_string()}, {"role", dds::to_string(e.role())},
                {"peer", e.peer().to_string()}, {"method", e.method().to_string()},
                {"request_id", e.request_id().to_string()}, {"code", e.code().to_string()},
                {"detail", e.detail().to_string()}, {"run_id", e.run_id()}, {"config_id", e.config_id()}}
               .dump()
        << "\n";
  }
  return 0;
}

/// With DDS Security, Fast DDS 2.9 can leave a pair of participants that never complete
/// their handshake (docs/security.md); the services renew theirs (service_main.hpp), a
/// client waits. After a wait that timed out: true (and said on `err`) when a service
/// (mrac-*) was discovered longer than half the wait ago and is still not authenticated,
/// so that a new participant, with a new handshake, may succeed where this one cannot.
bool renew_after_stuck_peer(dds::Participant& part, milliseconds waited, std::ostream& err) {
  for (const auto& [name, id] : part.unauthenticated(std::max(waited / 2, milliseconds(1000))))
    if (name.rfind("mrac-", 0) == 0) {
      err << "mrac ctl: " << name << " (" << id
          << ") was discovered and never authenticated with this participant (a stuck DDS Security handshake): "
             "trying once more with a new participant\n";
      return true;
    }
  return false;
}

using Call = std::function<std::optional<msg::CommandReply>(msg::Command)>;
using Report = std::function<int(const std::optional<msg::CommandReply>&)>;

/// `mrac ctl run`: configure (when a file is given), start, wait for the summary of that run.
int run_and_wait(CtlCommand& c, dds::Participant& part, dds::CommandClient& client,
                 const std::optional<config::ServiceConfig>& cfg, const Call& call, const Report& report,
                 std::ostream& out, std::ostream& err) {
  dds::Reader<msg::RunSummary> summaries(part, dds::topics::kRunSummary);
  if (cfg) {
    msg::Command m = client.make(msg::CMD_CONFIGURE);
    m.config(dds::to_msg(*cfg));
    const auto r = call(m);
    if (!r || !r->accepted()) return report(r);
  }
  msg::Command m = client.make(msg::CMD_START_RUN);
  try {
    m.spec(dds::to_msg(run_spec(c)));
  } catch (const std::invalid_argument& e) {
    throw InputError(e.what());
  }
  const auto r = call(m);
  if (!r || !r->accepted()) return report(r);
  err << "mrac ctl: run " << r->run_id() << " started\n";
  msg::RunSummary s;
  for (;;) {
    if (!summaries.take(s, microseconds(200000))) continue;
    if (s.run_id() != r->run_id()) continue;
    if (c.json) out << dds::to_json(s) << "\n";
    else
      out << "run " << s.run_id() << " " << dds::to_string(s.end()) << ": " << s.reason().to_string() << "; RMSE ("
          << s.window().to_string() << ") " << s.rmse_um() << " um (" << 100 * s.rmse_rel() << " %), theta_c "
          << s.theta_sequence() << " in force, " << s.theta_refusals() << " refused, " << s.ring_drops()
          << " ring drops\n";
    const std::string end = dds::to_string(s.end());
    return end == "fault" || end == "aborted" ? 3 : 0;
  }
}

}  // namespace

int run_ctl(CtlCommand& c, std::ostream& out, std::ostream& err) {
  return guarded("mrac ctl", err, [&]() -> int {
    if (c.domain != -1 && (c.domain < 0 || c.domain > 232))
      throw InputError("--domain " + std::to_string(c.domain) + " is out of range [0, 232]");
    if (!(c.timeout_s > 0.0) || c.timeout_s > 3600.0)
      throw InputError("--timeout " + std::to_string(c.timeout_s) + " s is out of range (0, 3600]");
    try {
      (void)dds::domain_id(c.domain);
    } catch (const std::invalid_argument& e) {
      throw InputError(e.what());
    }
    const milliseconds timeout(static_cast<long>(c.timeout_s * 1000));
    std::optional<config::ServiceConfig> cfg;
    if (!c.config.empty()) {
      try {
        cfg = config::load_service_config(c.config);
        config::validate(*cfg);
      } catch (const std::invalid_argument& e) {
        throw InputError(e.what());
      }
    }
    const bool twin = cfg && cfg->loop.daq == config::LoopSettings::Daq::kTwin;
    int want = 1;
    if (c.run->parsed()) want = c.services > 0 ? c.services : (twin ? 2 : 3);
    if (c.wait->parsed())
      want = c.services > 0 ? c.services : 3 - (c.no_plant ? 1 : 0) - (c.no_estimator ? 1 : 0) + (c.recorder ? 1 : 0);
    // A run needs the loop to have the plant on its DAQ topics (`daq: dds`) and the
    // estimator on its samples and theta_c too (readiness.hpp).
    LoopNeeds needs;
    needs.plant = c.wait->parsed() ? !c.no_plant : (c.run->parsed() && !twin && want >= 3);
    needs.estimator = c.wait->parsed() ? !c.no_estimator : (c.run->parsed() && want >= (twin ? 2 : 3));
    needs.recorder = c.wait->parsed() && c.recorder;
    // The waiting phase (status, audit, the services answering) is tried once more with a new
    // participant when it timed out next to a service stuck before authentication
    // (renew_after_stuck_peer); nothing was sent yet, so trying again changes nothing.
    std::unique_ptr<dds::Participant> owned;
    std::unique_ptr<dds::CommandClient> owned_client;
    for (int attempt = 0;; ++attempt) {
      owned_client.reset();
      owned.reset();
      owned = std::make_unique<dds::Participant>(c.domain, c.issuer);
      int rc = 0;
      bool printed = false;
      if (c.status->parsed()) rc = print_status(c, *owned, timeout, out, err, printed);
      else if (c.audit->parsed()) rc = print_audit(*owned, timeout, err, out);
      else {
        // Made only to send: reading the status needs no permission to command (the lab
        // shell's identity has none).
        owned_client = std::make_unique<dds::CommandClient>(*owned, c.issuer);
        rc = wait_ready("mrac ctl", *owned, *owned_client, want, needs, timeout, err);
      }
      if (rc == 5 && !printed && attempt == 0 && renew_after_stuck_peer(*owned, timeout, err)) continue;
      if (rc != 0 || c.status->parsed() || c.audit->parsed()) return rc;
      break;
    }
    dds::Participant& part = *owned;
    dds::CommandClient& client = *owned_client;
    if (c.wait->parsed()) {
      err << "mrac ctl: " << want << " services answer commands" << (needs.plant ? "; the loop has its mrac-plant" : "")
          << (needs.estimator ? "; the loop has its estimator" : "")
          << (needs.recorder ? "; the recorder reads the loop" : "") << (needs.recorder && needs.estimator ? " and the estimator" : "")
          << "\n";
      return 0;
    }
    auto call = [&](msg::Command cmd) -> std::optional<msg::CommandReply> {
      auto r = client.call(cmd, dds::responder_for(cmd.kind(), twin), timeout);
      if (!r) err << "mrac ctl: no reply to " << dds::to_string(cmd.kind()) << " within " << c.timeout_s << " s\n";
      return r;
    };
    auto report = [&](const std::optional<msg::CommandReply>& r) {
      if (!r) return 5;
      out << reply_json(*r).dump() << "\n";
      return r->accepted() ? 0 : 4;
    };
    if (c.configure->parsed()) {
      msg::Command m = client.make(msg::CMD_CONFIGURE);
      m.config(dds::to_msg(*cfg));
      return report(call(m));
    }
    if (c.start->parsed()) {
      msg::Command m = client.make(msg::CMD_START_RUN);
      try {
        m.spec(dds::to_msg(run_spec(c)));
      } catch (const std::invalid_argument& e) {
        throw InputError(e.what());
      }
      return report(call(m));
    }
    if (c.payload->parsed()) {
      msg::Command m = client.make(msg::CMD_SET_PAYLOAD);
      m.payload(c.on_off == "on");
      m.at_k(c.at_k);
      return report(call(m));
    }
    if (c.record_start->parsed() || c.record_stop->parsed()) {
      msg::Command m = client.make(c.record_start->parsed() ? msg::CMD_RECORD_START : msg::CMD_RECORD_STOP);
      if (c.label.size() > 48 || c.label.find_first_not_of("abcdefghijklmnopqrstuvwxyzABCDEFGHIJKLMNOPQRSTUVWXYZ0123456789_-") != std::string::npos)
        throw InputError("--label '" + c.label + "': at most 48 of [A-Za-z0-9_-]");
      m.label(c.label);
      return report(call(m));
    }
    for (auto [app, kind] : {std::pair{c.stop, msg::CMD_STOP_RUN}, {c.abort, msg::CMD_ABORT},
                             {c.clear, msg::CMD_CLEAR_FAULT}, {c.freeze, msg::CMD_FREEZE_ADAPTATION},
                             {c.resume, msg::CMD_RESUME_ADAPTATION}, {c.reset, msg::CMD_RESET_ESTIMATOR}})
      if (app->parsed()) return report(call(client.make(kind)));
    return run_and_wait(c, part, client, cfg, call, report, out, err);
  });
}

}  // namespace nanomrac::cli
