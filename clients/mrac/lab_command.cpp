#include "lab_command.hpp"

#include <unistd.h>

#include <cctype>
#include <cerrno>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <ctime>
#include <filesystem>
#include <fstream>
#include <iomanip>
#include <sstream>
#include <thread>

#include <google/protobuf/util/json_util.h>
#include <grpcpp/grpcpp.h>

#include "config/service_config.hpp"
#include "grpc/health/v1/health.grpc.pb.h"
#include "control/plant_model.hpp"
#include "lab/convert.hpp"
#include "nanomrac/lab/v1/lab.grpc.pb.h"
#include "lab_client.hpp"
#include "design_config.hpp"
#include "scan_command.hpp"
#include "terminal.hpp"

namespace nanomrac::cli {

namespace v1 = ::nanomrac::lab::v1;
namespace hv1 = ::grpc::health::v1;
using namespace labcli;  // NOLINT: mrac lab's own helpers


std::string missed_warning(double fraction, const std::string& what) {
  if (!(fraction > kWarnMissedFraction)) return "";
  char pct[32];
  std::snprintf(pct, sizeof pct, "%.1f %%", 100.0 * fraction);
  return what + " missed " + pct + " of its periods (realtime): it ran another controller than the one designed for "
         "its sampling period";
}

void print_status(std::ostream& out, const v1::StageStatus& s) {
  out << std::setprecision(6);
  out << "stage    " << state_name(s.state()) << (s.loop_reachable() ? "" : " (loop NOT reachable)")
      << (s.reason().empty() ? "" : ": " + s.reason()) << "\n";
  for (const auto& u : s.unsafe()) out << "UNSAFE   " << u << "\n";
  out << "run      " << (s.run().empty() ? "none" : s.run()) << (s.run_active() ? " (active)" : "") << ", t = "
      << s.run_time_s() << " s, config " << s.config_id() << "\n";
  out << "tracking rmse (last second) " << s.rmse_um() << " um, max " << s.max_err_um() << " um\n";
  // 0, 0, 0 until the run's first estimate (lab.proto).
  if (s.b0() == 0.0 && s.a1() == 0.0 && s.a0() == 0.0) out << "estimate none yet\n";
  else out << "estimate b0 " << s.b0() << ", a1 " << s.a1() << ", a0 " << s.a0() << "\n";
  const auto& c = s.counters();
  out << "counters theta_c " << c.theta_sequence() << " (refused " << c.theta_refusals() << "), overruns "
      << c.overruns() << " (" << 100.0 * c.missed_fraction() << " % of the periods), saturations " << c.saturations()
      << ", ring drops " << c.ring_drops() << ", blocks " << c.blocks_published() << "\n";
  if (const std::string w = missed_warning(c.missed_fraction(), "the run"); !w.empty()) out << "WARNING  " << w << "\n";
  for (const auto& n : s.nodes())
    out << "node     " << n.node() << ": " << state_name(n.state()) << ", processed " << n.processed() << ", gaps "
        << n.gaps() << " (" << std::setprecision(2) << n.age_s() << " s ago)" << std::setprecision(6) << "\n";
  out << "lease    " << (s.lease().held() ? s.lease().holder() + " (" + std::to_string(s.lease().expires_in_s()) + " s left)"
                                         : std::string("free"))
      << "\n";
}

void print_validation(std::ostream& out, const std::string& file, const v1::ValidateConfigResponse& r) {
  const auto& d = r.design();
  out << file << ": valid. Design (Table I case 1 stage): S bandwidth " << d.s_bandwidth_hz() << " Hz, ||S||inf "
      << d.s_peak().value() << " at " << d.s_peak().f_hz() << " Hz, " << (d.stable() ? "stable" : "UNSTABLE")
      << ", eq. (10) margin " << d.robustness().margin()
      << (d.robustness().satisfied() ? " (satisfied)" : " (NOT satisfied: not robust to the uncertainty it must cover)")
      << "\n";
}

int validation_exit_code(const v1::ValidateConfigResponse& r) {
  return r.design().robustness().satisfied() ? 0 : kExitNotRobust;
}

namespace labcli {

void print_run(std::ostream& out, const v1::Run& r) {
  out << std::setprecision(6);
  out << r.name() << ": " << (r.active() ? "active" : end_name(r.summary().end()));
  if (r.spec().reference() == v1::REFERENCE_EXCITATION) {
    // An identification run: its excitation, not a preset's duration it does not use.
    std::string kind = v1::ExcitationKind_Name(r.spec().excitation());
    kind = kind.rfind("EXCITATION_KIND_", 0) == 0 ? kind.substr(16) : kind;
    for (char& ch : kind) ch = static_cast<char>(std::tolower(static_cast<unsigned char>(ch)));
    out << ", identification: " << (kind == "unspecified" ? "multisine" : kind) << " of " << r.spec().excitation_amplitude()
        << (r.spec().open_loop() ? " V at the DAC (open loop)" : " um reference (closed loop)") << " in [" << r.spec().f_lo_hz() << ", "
        << r.spec().f_hi_hz() << "] Hz, config " << r.config_id() << " (mrac lab ident, GetIdentification)\n";
  } else {
    out << ", preset " << r.spec().preset() << ", duration " << r.spec().duration_s() << " s, config " << r.config_id() << "\n";
  }
  print_notes(out, r);
  if (r.has_summary()) {
    const auto& s = r.summary();
    out << "  " << s.samples() << " samples; RMSE over the " << s.window() << " " << s.rmse_um() << " um ("
        << 100 * s.rmse_rel() << " %), max " << s.max_err_um() << " um\n";
    if (s.has_move()) {
      const auto ms = [](double v) { return std::isfinite(v) ? std::to_string(v) + " ms" : std::string("never (within the hold)"); };
      out << "  move: settles to +-" << r.spec().settle_band_pct() << " % in " << ms(s.move().stage_ms())
          << " (the reference model in " << ms(s.move().reference_model_ms()) << ", the profile in "
          << ms(s.move().reference_ms()) << ")\n";
    }
    if (s.has_final_estimate())
      out << "  final estimate b0 " << s.final_estimate().b0() << ", a1 " << s.final_estimate().a1() << ", a0 "
          << s.final_estimate().a0() << "\n";
    out << "  theta_c applied " << s.theta_applied() << ", refused " << s.theta_refusals() << ", estimator losses "
        << s.estimator_losses() << ", ring drops " << s.ring_drops() << ", overruns " << s.overruns() << " ("
        << 100.0 * s.missed_fraction() << " % of the periods)\n";
    if (!s.reason().empty()) out << "  " << s.reason() << "\n";
    if (const std::string w = missed_warning(s.missed_fraction(), r.name()); !w.empty()) out << "  WARNING: " << w << "\n";
  }
}

int run_exit(const v1::Run& r) {
  return r.summary().end() == v1::RUN_END_FAULT || r.summary().end() == v1::RUN_END_ABORTED ||
                 r.summary().end() == v1::RUN_END_LOST
             ? 3
             : 0;
}

v1::Run wait_run(Client& cl, const LabCommand& c, const std::string& name, std::ostream& err) {
  const auto t0 = std::chrono::steady_clock::now();
  ProgressBar bar("run");
  v1::GetRunRequest req;
  req.set_name(name.empty() ? "runs/current" : name);
  auto lease_checked = t0;
  for (;;) {
    // The lease this command's token holds is renewed while it waits (every 2 s, when it has
    // less than 10 s left): a run that outlasts the lease's ttl is not left without its holder.
    if (std::chrono::steady_clock::now() - lease_checked > std::chrono::seconds(2)) {
      lease_checked = std::chrono::steady_clock::now();
      try {
        const auto l = cl.call<v1::GetLeaseRequest, v1::Lease>("GetLease", &v1::Lab::Stub::GetLease, {});
        if (l.held() && !l.lease_id().empty() && l.expires_in_s() < 10.0) {
          v1::RenewLeaseRequest rn;
          rn.set_lease_id(l.lease_id());
          rn.set_ttl_s(30.0);
          (void)cl.call<v1::RenewLeaseRequest, v1::Lease>("RenewLease", &v1::Lab::Stub::RenewLease, rn);
        }
      } catch (const std::exception&) {
        // (A lease that cannot be renewed is the run's concern, not the wait's: it goes on.)
      }
    }
    const auto r = cl.call<v1::GetRunRequest, v1::Run>("GetRun", &v1::Lab::Stub::GetRun, req);
    if (r.has_summary()) return r;
    req.set_name(r.name());
    const auto s = cl.call<v1::GetStatusRequest, v1::StageStatus>("GetStatus", &v1::Lab::Stub::GetStatus, {});
    char rmse[64] = "";
    if (s.run_active() && std::isfinite(s.rmse_um()) && s.rmse_um() > 0)
      std::snprintf(rmse, sizeof rmse, "RMSE %.3g nm", 1e3 * s.rmse_um());
    if (!s.loop_reachable())
      bar.waiting("no loop reachable (its status is " + std::to_string(s.loop_status_age_s()) + " s old)");
    else if (!s.run_active() && s.run() != r.name())
      bar.waiting(r.name() + " has not started: " + (s.run().empty() ? std::string("no run is active") : s.run() + " runs"));
    else if (r.spec().reference() == v1::REFERENCE_EXCITATION && s.counters().k() > 0 && s.run_time_s() > 0) {
      // An identification run lasts its excitation (duration_s unused): samples at the run's rate.
      try {
        const double fs = static_cast<double>(s.counters().k()) / s.run_time_s();
        const std::uint64_t n = lab::from_proto(r.spec(), "spec").samples(std::round(fs));
        if (n > 0) bar.update(static_cast<std::size_t>(std::min<std::uint64_t>(s.counters().k(), n)), static_cast<std::size_t>(n), rmse);
      } catch (const std::invalid_argument&) {
      }
    } else if (r.spec().duration_s() > 0)
      bar.update(static_cast<std::size_t>(std::min(s.run_time_s(), r.spec().duration_s()) * 1000),
                 static_cast<std::size_t>(r.spec().duration_s() * 1000), rmse);
    if (c.wait_s > 0 && std::chrono::steady_clock::now() - t0 > std::chrono::duration<double>(c.wait_s))
      throw Failure{5, r.name() + " did not end within " + std::to_string(c.wait_s) + " s"};
    (void)err;
    std::this_thread::sleep_for(std::chrono::milliseconds(200));
  }
}

v1::RunSpec spec_of(const LabCommand& c, CLI::App* sub) {
  v1::RunSpec s;
  if (!c.file.empty()) {
    config::ServiceConfig cfg;
    try {
      cfg = config::load_service_config(c.file);
    } catch (const std::invalid_argument& e) {
      throw Failure{2, e.what()};
    }
    s = lab::to_proto(cfg.run);
  }
  auto given = [&](const char* f) { return sub->count(f) > 0; };
  if (given("--preset") && builtin_preset(c.preset)) {  // else a gateway preset (start_run)
    s = v1::RunSpec{};
    s.set_preset(c.preset);
  }
  if (given("--duration")) s.set_duration_s(c.duration);
  if (given("--change-time")) {
    s.set_change_time_s(c.change_time);
    s.set_no_payload_change(false);
  }
  if (given("--no-change")) {
    s.clear_change_time_s();
    s.set_no_payload_change(true);
  }
  if (given("--amplitude")) s.set_amplitude_um(c.amplitude);
  if (given("--fr")) s.set_fr_hz(c.fr);
  if (given("--frozen")) s.set_adapt(false);
  if (given("--payload-at-start")) s.set_payload_at_start(true);
  if (given("--clock")) {
    if (c.clock == "realtime") s.set_clock(v1::CLOCK_MODE_REALTIME);
    else if (c.clock == "lockstep") s.set_clock(v1::CLOCK_MODE_LOCKSTEP);
    else if (c.clock == "freerun") s.set_clock(v1::CLOCK_MODE_FREERUN);
    else throw Failure{2, "--clock '" + c.clock + "' is unknown (allowed: realtime, lockstep, freerun)"};
  }
  return s;
}

void add_spec_flags(CLI::App* sub, LabCommand& c) {
  sub->add_option("--config", c.file, "take the spec from this YAML's experiment section");
  sub->add_option("--duration", c.duration, "seconds (0: until stopped)");
  sub->add_option("--change-time", c.change_time, "payload change at this time (s)");
  sub->add_flag("--no-change", c.no_change, "the payload never changes");
  sub->add_option("--amplitude", c.amplitude, "reference amplitude (um)");
  sub->add_option("--fr", c.fr, "reference frequency (Hz)");
  sub->add_flag("--frozen", c.frozen, "adaptation frozen");
  sub->add_flag("--payload-at-start", c.payload_at_start, "payload on from the start");
  sub->add_option("--clock", c.clock, "realtime | lockstep | freerun (default: the configured one)");
}

v1::Run start_run(Client& cl, const LabCommand& c, const v1::RunSpec& spec) {
  v1::StartRunRequest req;
  *req.mutable_spec() = spec;
  // A gateway's experiment preset (run start --preset NAME that is not a built-in one): the
  // spec's flags given over it.
  if (!c.preset.empty() && !builtin_preset(c.preset)) req.set_preset(preset_ref(c.preset));
  *req.mutable_notes() = notes_of(c);
  req.set_request_id(c.request_id.empty() ? request_id() : c.request_id);
  return cl.call<v1::StartRunRequest, v1::Run>("StartRun", &v1::Lab::Stub::StartRun, req);
}

}  // namespace labcli

namespace {

template <typename Req>
int simple_command(Client& cl, const LabCommand& c, std::ostream& out, const char* what,
                   grpc::Status (v1::Lab::Stub::*fn)(grpc::ClientContext*, const Req&, v1::CommandResult*), Req req) {
  req.set_request_id(c.request_id.empty() ? request_id() : c.request_id);
  const auto r = cl.call<Req, v1::CommandResult>(what, fn, req);
  if (c.json) out << json_of(r) << "\n";
  else out << what << ": accepted by " << r.responder() << " (" << state_name(r.state()) << ")"
           << (r.reason().empty() ? "" : ": " + r.reason()) << "\n";
  return 0;
}

void print_recording(std::ostream& out, const v1::Recording& r) {
  out << std::setprecision(6);
  out << r.name() << ": " << r.size_bytes() << " bytes, "
      << (r.recording() ? "recording" : r.complete() ? "complete" : "incomplete") << ", " << r.mode();
  if (r.run_id() != 0) out << " runs/" << r.run_id();
  if (!r.label().empty()) out << " '" << r.label() << "'";
  out << ", " << r.message_count() << " messages";
  if (!r.end().empty()) out << ", " << r.end();
  if (!std::isnan(r.rmse_um())) out << ", rmse " << r.rmse_um() << " um";
  if (!r.preset().empty()) out << ", " << r.preset();
  if (!r.sample().empty()) out << ", sample '" << r.sample() << "'";
  if (r.tags_size() > 0) {
    std::string t;
    for (const auto& x : r.tags()) t += (t.empty() ? "" : ",") + x;
    out << " [" << t << "]";
  }
  if (!r.problem().empty()) out << " (" << r.problem() << ")";
  out << "\n";
}

void print_recorder(std::ostream& out, const v1::RecorderStatus& s) {
  out << "recorder " << state_name(s.state()) << (s.reason().empty() ? "" : ": " + s.reason()) << "\n";
  out << "file     " << (s.file().empty() ? "none" : s.file()) << (s.run_id() ? " (runs/" + std::to_string(s.run_id()) + ")" : "")
      << ", " << s.open_files() << " open, " << s.files_closed() << " closed\n";
  out << "messages received " << s.received() << ", written " << s.written() << ", lost " << s.lost() << "; "
      << s.bytes() << " bytes\n";
  if (!s.error().empty()) out << "error    " << s.error() << "\n";
  out << "status   " << std::setprecision(2) << s.age_s() << " s old, directory " << s.directory() << std::setprecision(6)
      << "\n";
}

// One subcommand's context: the client, the parsed command, the streams; json_or prints the
// message as JSON with --json, else the text view.
struct Ctx {
  Client& cl;
  LabCommand& c;
  std::ostream& out;
  std::ostream& err;
  std::tuple<Client&, LabCommand&, std::ostream&, std::ostream&> parts() { return {cl, c, out, err}; }
  template <typename Text>
  void json_or(const google::protobuf::Message& m, Text&& text) {
    if (c.json) out << json_of(m) << "\n";
    else text();
  }
};

int cmd_health(Ctx& x) {
  auto [cl, c, out, err] = x.parts();
  const auto until = std::chrono::steady_clock::now() + std::chrono::duration<double>(c.wait_s);
  for (;;) {
    grpc::ClientContext ctx;
    ctx.set_deadline(std::chrono::system_clock::now() + std::chrono::seconds(2));
    hv1::HealthCheckRequest req;
    hv1::HealthCheckResponse resp;
    const grpc::Status st = cl.health().Check(&ctx, req, &resp);
    const bool serving = st.ok() && resp.status() == hv1::HealthCheckResponse::SERVING;
    if (serving || std::chrono::steady_clock::now() >= until) {
      out << (st.ok() ? hv1::HealthCheckResponse::ServingStatus_Name(resp.status())
                      : std::string("UNREACHABLE: ") + st.error_message())
          << "\n";
      return serving ? 0 : 5;
    }
    std::this_thread::sleep_for(std::chrono::milliseconds(200));
  }
}

int cmd_status(Ctx& x) {
  auto [cl, c, out, err] = x.parts();
  const auto s = cl.call<v1::GetStatusRequest, v1::StageStatus>("GetStatus", &v1::Lab::Stub::GetStatus, {});
  x.json_or(s, [&] { print_status(out, s); });
  return 0;
}

int cmd_watch(Ctx& x) {
  auto [cl, c, out, err] = x.parts();
  return watch(cl, c, out);
}

int cmd_config_get(Ctx& x) {
  auto [cl, c, out, err] = x.parts();
  out << json_of(cl.call<v1::GetConfigRequest, v1::Configuration>("GetConfig", &v1::Lab::Stub::GetConfig, {})) << "\n";
  return 0;
}

int cmd_config_validate(Ctx& x) {
  auto [cl, c, out, err] = x.parts();
  v1::ValidateConfigRequest req;
  *req.mutable_source() = source_of(c.file);
  const auto r = cl.call<v1::ValidateConfigRequest, v1::ValidateConfigResponse>(
      "ValidateConfig", &v1::Lab::Stub::ValidateConfig, req, std::max(c.timeout_s, 60.0));
  x.json_or(r, [&] { print_validation(out, c.file, r); });
  return validation_exit_code(r);
}

int cmd_config_apply(Ctx& x) {
  auto [cl, c, out, err] = x.parts();
  v1::ApplyConfigRequest req;
  *req.mutable_source() = source_of(c.file);
  req.set_request_id(c.request_id.empty() ? request_id() : c.request_id);
  const auto r = cl.call<v1::ApplyConfigRequest, v1::ApplyConfigResponse>("ApplyConfig", &v1::Lab::Stub::ApplyConfig,
                                                                         req, std::max(c.timeout_s, 60.0));
  x.json_or(r, [&] { out << c.file << ": applied as configuration " << r.applied().config_id() << "\n"; });
  return 0;
}

int cmd_design(Ctx& x) {
  auto [cl, c, out, err] = x.parts();
  v1::AnalyzeDesignRequest req;
  auto given = [&](const char* f) { return c.design->count(f) > 0; };
  if (given("--b0") || given("--a1") || given("--a0")) {
    // A flag not given keeps the design's default plant (Table I, with payload).
    constexpr auto& d = control::table1::kWithPayload;
    req.mutable_plant()->set_b0(given("--b0") ? c.b0 : d.b0);
    req.mutable_plant()->set_a1(given("--a1") ? c.a1 : d.a1);
    req.mutable_plant()->set_a0(given("--a0") ? c.a0 : d.a0);
  }
  if (given("--fc")) req.mutable_design()->set_fc(c.fc);
  if (given("--fm")) req.mutable_design()->set_fm(c.fm);
  if (given("--fl")) req.mutable_design()->set_fl(c.fl);
  if (given("--fs")) req.mutable_design()->set_fs(c.fs);
  req.set_bode_points(c.bode);
  const auto r = cl.call<v1::AnalyzeDesignRequest, v1::DesignReport>("AnalyzeDesign", &v1::Lab::Stub::AnalyzeDesign,
                                                                     req, std::max(c.timeout_s, 60.0));
  x.json_or(r, [&] {
    out << "S bandwidth " << r.s_bandwidth_hz() << " Hz, ||S||inf " << r.s_peak().value() << " at " << r.s_peak().f_hz()
        << " Hz; T bandwidth " << r.t_bandwidth_hz() << " Hz; " << (r.stable() ? "stable" : "UNSTABLE")
        << "; eq. (10) " << r.robustness().margin() << " at " << r.robustness().margin_hz() << " Hz"
        << (r.robustness().satisfied() ? " (satisfied)" : " (NOT satisfied)") << "\n";
  });
  return 0;
}

int cmd_run_start(Ctx& x) {
  auto [cl, c, out, err] = x.parts();
  const auto r = start_run(cl, c, spec_of(c, c.run_start));
  if (!c.wait_end) {
    x.json_or(r, [&] { out << "started " << r.name() << "\n"; });
    return 0;
  }
  err << "started " << r.name() << "\n";
  const auto done = wait_run(cl, c, r.name(), err);
  x.json_or(done, [&] { print_run(out, done); });
  return run_exit(done);
}

int cmd_scan(Ctx& x) { return stage_scan(x.cl, x.c, x.out, x.err); }
int cmd_move(Ctx& x) { return stage_move(x.cl, x.c, x.out, x.err); }
int cmd_ident(Ctx& x) { return stage_ident(x.cl, x.c, x.out, x.err); }
int cmd_wave(Ctx& x) { return stage_wave(x.cl, x.c, x.out, x.err); }

int cmd_run_stop(Ctx& x) {
  auto [cl, c, out, err] = x.parts();
  v1::StopRunRequest req;
  req.set_name(c.run_name);
  req.set_request_id(c.request_id.empty() ? request_id() : c.request_id);
  const auto r = cl.call<v1::StopRunRequest, v1::Run>("StopRun", &v1::Lab::Stub::StopRun, req);
  x.json_or(r, [&] { print_run(out, r); });
  return 0;
}

int cmd_run_wait(Ctx& x) {
  auto [cl, c, out, err] = x.parts();
  const auto r = wait_run(cl, c, c.run_name, err);
  x.json_or(r, [&] { print_run(out, r); });
  return run_exit(r);
}

int cmd_run_show(Ctx& x) {
  auto [cl, c, out, err] = x.parts();
  v1::GetRunRequest req;
  req.set_name(c.run_name.empty() ? "runs/current" : c.run_name);
  const auto r = cl.call<v1::GetRunRequest, v1::Run>("GetRun", &v1::Lab::Stub::GetRun, req);
  x.json_or(r, [&] { print_run(out, r); });
  return 0;
}

int cmd_samples(Ctx& x) {
  auto [cl, c, out, err] = x.parts();
  return samples_csv(cl, c, out, err);
}

int cmd_estimates(Ctx& x) {
  auto [cl, c, out, err] = x.parts();
  return estimates_csv(cl, c, out);
}

int cmd_lease(Ctx& x) {
  auto [cl, c, out, err] = x.parts();
  v1::Lease l;
  if (c.lease_acquire->parsed()) {
    v1::AcquireLeaseRequest req;
    req.set_ttl_s(c.ttl);
    l = cl.call<v1::AcquireLeaseRequest, v1::Lease>("AcquireLease", &v1::Lab::Stub::AcquireLease, req);
  } else if (c.lease_renew->parsed()) {
    v1::RenewLeaseRequest req;
    req.set_lease_id(c.lease_id);
    req.set_ttl_s(c.ttl);
    l = cl.call<v1::RenewLeaseRequest, v1::Lease>("RenewLease", &v1::Lab::Stub::RenewLease, req);
  } else if (c.lease_release->parsed()) {
    v1::ReleaseLeaseRequest req;
    req.set_lease_id(c.lease_id);
    l = cl.call<v1::ReleaseLeaseRequest, v1::Lease>("ReleaseLease", &v1::Lab::Stub::ReleaseLease, req);
  } else if (c.lease_break->parsed()) {
    v1::BreakLeaseRequest req;
    req.set_reason(c.reason);
    l = cl.call<v1::BreakLeaseRequest, v1::Lease>("BreakLease", &v1::Lab::Stub::BreakLease, req);
  } else {
    l = cl.call<v1::GetLeaseRequest, v1::Lease>("GetLease", &v1::Lab::Stub::GetLease, {});
  }
  x.json_or(l, [&] {
    if (c.lease_acquire->parsed() || c.lease_renew->parsed()) {
      out << l.lease_id() << "\n";  // the handle for renew and release
      // Where it is acquired, when it expires (stderr: stdout stays the handle alone, for scripts).
      const std::time_t until = std::time(nullptr) + static_cast<std::time_t>(std::lround(l.expires_in_s()));
      char hhmmss[16];
      std::strftime(hhmmss, sizeof hhmmss, "%H:%M:%S", std::localtime(&until));
      err << "mrac lab: the lease is held by " << l.holder() << " until " << hhmmss << " (in " << std::lround(l.expires_in_s())
          << " s); mrac lab lease renew " << l.lease_id() << " extends it, and a command that waits for a run renews it\n";
    }
    else if (c.lease_break->parsed())
      out << (l.held() ? "broke the lease of " + l.holder() : std::string("no lease was held")) << "\n";
    else
      out << (l.held() ? "held by " + l.holder() + " for " + std::to_string(l.expires_in_s()) + " s" : std::string("free"))
          << "\n";
  });
  return 0;
}

int cmd_abort(Ctx& x) {
  auto [cl, c, out, err] = x.parts();
  return simple_command(cl, c, out, "Abort", &v1::Lab::Stub::Abort, v1::AbortRequest{});
}

int cmd_clear_fault(Ctx& x) {
  auto [cl, c, out, err] = x.parts();
  return simple_command(cl, c, out, "ClearFault", &v1::Lab::Stub::ClearFault, v1::ClearFaultRequest{});
}

int cmd_payload(Ctx& x) {
  auto [cl, c, out, err] = x.parts();
  if (c.on_off != "on" && c.on_off != "off") throw Failure{2, "payload '" + c.on_off + "': on or off"};
  v1::SetPayloadRequest req;
  req.set_payload(c.on_off == "on");
  req.set_at_k(c.at_k);
  return simple_command(cl, c, out, "SetPayload", &v1::Lab::Stub::SetPayload, req);
}

int cmd_freeze(Ctx& x) {
  auto [cl, c, out, err] = x.parts();
  return simple_command(cl, c, out, "FreezeAdaptation", &v1::Lab::Stub::FreezeAdaptation, v1::FreezeAdaptationRequest{});
}

int cmd_resume(Ctx& x) {
  auto [cl, c, out, err] = x.parts();
  return simple_command(cl, c, out, "ResumeAdaptation", &v1::Lab::Stub::ResumeAdaptation, v1::ResumeAdaptationRequest{});
}

int cmd_reset(Ctx& x) {
  auto [cl, c, out, err] = x.parts();
  return simple_command(cl, c, out, "ResetEstimator", &v1::Lab::Stub::ResetEstimator, v1::ResetEstimatorRequest{});
}

int cmd_record_start(Ctx& x) {
  auto [cl, c, out, err] = x.parts();
  v1::StartRecordingRequest req;
  req.set_label(c.label);
  req.set_request_id(c.request_id.empty() ? request_id() : c.request_id);
  const auto r = cl.call<v1::StartRecordingRequest, v1::Recording>("StartRecording", &v1::Lab::Stub::StartRecording, req);
  x.json_or(r, [&] { out << "recording " << r.name() << "\n"; });
  return 0;
}

int cmd_record_stop(Ctx& x) {
  auto [cl, c, out, err] = x.parts();
  v1::StopRecordingRequest req;
  req.set_label(c.label);
  req.set_request_id(c.request_id.empty() ? request_id() : c.request_id);
  const auto r = cl.call<v1::StopRecordingRequest, v1::StopRecordingResponse>("StopRecording",
                                                                            &v1::Lab::Stub::StopRecording, req);
  x.json_or(r, [&] { out << r.reason() << "\n"; });
  return 0;
}

int cmd_record_list(Ctx& x) {
  auto [cl, c, out, err] = x.parts();
  v1::ListRecordingsRequest req;
  v1::ListRecordingsResponse all;
  do {  // every page
    req.set_page_size(1000);
    auto r = cl.call<v1::ListRecordingsRequest, v1::ListRecordingsResponse>("ListRecordings",
                                                                          &v1::Lab::Stub::ListRecordings, req,
                                                                          std::max(c.timeout_s, 60.0));
    for (auto& x : *r.mutable_recordings()) *all.add_recordings() = std::move(x);
    all.set_total(r.total());
    req.set_page_token(r.next_page_token());
  } while (!req.page_token().empty());
  x.json_or(all, [&] {
    for (const auto& x : all.recordings()) print_recording(out, x);
    if (all.recordings().empty()) out << "no recordings\n";
  });
  return 0;
}

int cmd_record_status(Ctx& x) {
  auto [cl, c, out, err] = x.parts();
  const auto r = cl.call<v1::GetRecorderStatusRequest, v1::RecorderStatus>("GetRecorderStatus",
                                                                         &v1::Lab::Stub::GetRecorderStatus, {});
  x.json_or(r, [&] { print_recorder(out, r); });
  return 0;
}

int cmd_record_download(Ctx& x) {
  auto [cl, c, out, err] = x.parts();
  return download(cl, c, out);
}

// The subcommands: each parsed one runs its handler.
int dispatch(LabCommand& c, std::ostream& out, std::ostream& err) {
  Client cl(c);
  Ctx x{cl, c, out, err};
  const std::pair<CLI::App*, int (*)(Ctx&)> table[] = {
      {c.health, cmd_health},
      {c.status, cmd_status},
      {c.watch, cmd_watch},
      {c.config_get, cmd_config_get},
      {c.config_validate, cmd_config_validate},
      {c.config_apply, cmd_config_apply},
      {c.design, cmd_design},
      {c.run_start, cmd_run_start},
      {c.scan, cmd_scan},
      {c.move, cmd_move},
      {c.wave, cmd_wave},
      {c.ident, cmd_ident},
      {c.run_stop, cmd_run_stop},
      {c.run_wait, cmd_run_wait},
      {c.run_show, cmd_run_show},
      {c.samples, cmd_samples},
      {c.estimates, cmd_estimates},
      {c.lease_acquire, cmd_lease},
      {c.lease_renew, cmd_lease},
      {c.lease_release, cmd_lease},
      {c.lease_break, cmd_lease},
      {c.lease_show, cmd_lease},
      {c.abort, cmd_abort},
      {c.clear_fault, cmd_clear_fault},
      {c.payload, cmd_payload},
      {c.freeze, cmd_freeze},
      {c.resume, cmd_resume},
      {c.reset, cmd_reset},
      {c.record_start, cmd_record_start},
      {c.record_stop, cmd_record_stop},
      {c.record_list, cmd_record_list},
      {c.record_status, cmd_record_status},
      {c.record_download, cmd_record_download},
  };
  for (const auto& [sub, run] : table)
    if (sub->parsed()) return run(x);
  if (const int rc = book_command(cl, c, out, err); rc >= 0) return rc;
  err << "mrac lab: a subcommand is needed (mrac lab --help)\n";
  return 2;
}

}  // namespace

void add_lab_command(CLI::App& app, LabCommand& c) {
  CLI::App* l = app.add_subcommand("lab", "drive a stage remotely through mrac-gateway (gRPC, TLS, token)");
  c.sub = l;
  l->require_subcommand(1);
  l->fallthrough();  // the global flags also after the subcommand: mrac lab run show --json
  l->add_option("--server", c.server, "gateway host:port (default $NANOMRAC_SERVER, 127.0.0.1:50051)");
  l->add_option("--token-file", c.token_file, "file with the bearer token (default $NANOMRAC_TOKEN_FILE)");
  l->add_option("--ca", c.ca, "CA certificate of the gateway's (default $NANOMRAC_CA; else the system's)");
  l->add_option("--client-cert", c.client_cert, "client certificate (mutual TLS)");
  l->add_option("--client-key", c.client_key, "client key (mutual TLS)");
  l->add_flag("--insecure", c.insecure, "plaintext (a gateway started with --insecure on loopback)");
  l->add_option("--timeout", c.timeout_s, "seconds per call")->capture_default_str();
  l->add_flag("--json", c.json, "print the answer as JSON (the proto's field names)");
  l->add_option("--request-id", c.request_id, "request id of a mutation (default: a fresh one); a retry with the same id is not executed twice");

  c.status = l->add_subcommand("status", "the stage's state, run, tracking, estimate, counters, nodes, lease");
  c.health = l->add_subcommand("health", "grpc.health.v1: SERVING while the loop is reachable");
  c.health->add_option("--wait", c.wait_s, "wait up to this many seconds for SERVING");
  c.watch = l->add_subcommand("watch", "a live view of the status, refreshing in place");
  c.watch->add_option("--period-ms", c.period_ms, "refresh period")->capture_default_str();
  c.watch->add_option("--count", c.count, "stop after this many updates (0: never)");
  c.config = l->add_subcommand("config", "the configuration in force; validate or apply a YAML file");
  c.config->require_subcommand(1);
  c.config->fallthrough();
  c.config_get = c.config->add_subcommand("get", "the configuration in force (JSON)");
  c.config_validate = c.config->add_subcommand(
      "validate", "check a YAML file and analyse its design, applying nothing; exit 6 if the design fails eq. (10)");
  c.config_validate->add_option("FILE", c.file)->required();
  c.config_apply = c.config->add_subcommand("apply", "apply a YAML file (admin, with the lease)");
  c.config_apply->add_option("FILE", c.file)->required();
  c.design = l->add_subcommand("design", "the MRC design analysis on the gateway (as mrac design)");
  for (auto [flag, v] : {std::pair{"--b0", &c.b0}, {"--a1", &c.a1}, {"--a0", &c.a0}, {"--fc", &c.fc}, {"--fm", &c.fm},
                         {"--fl", &c.fl}, {"--fs", &c.fs}})
    c.design->add_option(flag, *v);
  c.design->add_option("--bode", c.bode, "Bode points to return (with --json)");
  c.run = l->add_subcommand("run", "start, stop, wait for, show and list runs");
  c.run->require_subcommand(1);
  c.run->fallthrough();
  c.run_start = c.run->add_subcommand("start", "start a run (operator, with the lease)");
  c.run_start->add_option("--preset", c.preset,
                          "payload-step | stationary-1 | stationary-2 | stationary-3, or an experiment preset kept on "
                          "the gateway (mrac lab preset list): the other flags given over it");
  add_spec_flags(c.run_start, c);
  add_notes_flags(c.run_start, c);
  c.run_start->add_flag("--wait", c.wait_end, "wait for the run's end and print its summary");
  c.run_start->add_option("--wait-timeout", c.wait_s, "give up waiting after this many seconds (0: never)");
  c.run_stop = c.run->add_subcommand("stop", "stop the active run");
  c.scan = l->add_subcommand("scan", "a raster scan of the two-axis stage (operator, with the lease): lines as they complete, "
                                     "then the frames' figures (the stage runs loop.daq: twin)");
  c.scan->add_option("--line-rate", c.line_rate, "fast-axis lines per second (Hz)")->capture_default_str();
  c.scan->add_option("--range", c.range, "fast-axis range, peak to peak (um)")->capture_default_str();
  c.scan->add_option("--slow-range", c.slow_range, "slow-axis range (um; default: --range)");
  c.scan->add_option("--lines", c.lines, "lines per frame")->capture_default_str();
  c.scan->add_option("--pixels", c.pixels, "pixels per line")->capture_default_str();
  c.scan->add_option("--frames", c.frames, "frames")->capture_default_str();
  c.scan->add_option("--turnaround", c.turnaround, "fraction of each half-line spent turning")->capture_default_str();
  c.scan->add_option("--slow", c.slow, "staircase | ramp")->capture_default_str();
  c.scan->add_option("--wait-timeout", c.wait_s, "give up waiting after this many seconds (0: never)");
  c.move = l->add_subcommand("move", "a point-to-point move of one axis of the stage (operator, with the lease): "
                                     "its settling to +-1 % beside the reference model's");
  c.move->add_option("--axis", c.axis, "x | y | z (z: a stage of 3 axes)")->capture_default_str()->check(CLI::IsMember({"x", "y", "z"}));
  c.move->add_option("--distance", c.distance, "um, from 0")->capture_default_str();
  c.move->add_flag("--step", c.step, "a step (the profile over within a sample)");
  c.move->add_option("--velocity", c.velocity, "the jerk-limited profile's velocity bound (um/s; default: the run's, 1000)");
  c.move->add_option("--acceleration", c.acceleration, "its acceleration bound (um/s^2; default 1e6)");
  c.move->add_option("--jerk", c.jerk, "its jerk bound (um/s^3; default 1e9)");
  c.move->add_option("--hold", c.hold_ms, "held after the profile (ms; default 30)");
  c.move->add_option("--band", c.band_pct, "the settling band (% of the distance; default 1)");
  c.move->add_option("--wait-timeout", c.wait_s, "give up waiting after this many seconds (0: never)");
  c.ident = l->add_subcommand("ident", "measure the stage's frequency response through the services (operator, with the lease): "
                                       "an identification run, then its response and the fit of eq. (1) (docs/ident.md)");
  c.ident->add_option("--excitation", c.excitation, "noise | chirp | prbs | multisine | sine (stepped)")->capture_default_str();
  c.ident->add_option("--amplitude", c.exc_amplitude, "the peak: V of the DAC (open loop; default 2) or um of the reference (closed loop; default 0.2)");
  c.ident->add_option("--offset", c.exc_offset, "the offset (V or um)")->capture_default_str();
  c.ident->add_option("--f-lo", c.f_lo, "the band's lower edge (Hz)")->capture_default_str();
  c.ident->add_option("--f-hi", c.f_hi, "the band's upper edge (Hz)")->capture_default_str();
  c.ident->add_option("--period", c.exc_period, "samples per period or Welch segment")->capture_default_str();
  c.ident->add_option("--periods", c.exc_periods, "measured periods (noise: segments)")->capture_default_str();
  c.ident->add_option("--settle-periods", c.exc_settle_periods, "periods before the measured ones")->capture_default_str();
  c.ident->add_option("--lines", c.exc_lines, "multisine lines; stepped-sine frequencies")->capture_default_str();
  c.ident->add_option("--cycles", c.exc_cycles, "stepped sine: cycles per frequency")->capture_default_str();
  c.ident->add_option("--settle", c.exc_settle, "stepped sine: settling per frequency (s)")->capture_default_str();
  c.ident->add_flag("--closed-loop", c.closed_loop, "the excitation as the loop's reference (theta_c fixed)");
  c.ident->add_flag("--payload", c.payload_at_start, "the twin's stage with the payload");
  c.ident->add_option("--modes", c.modes, "higher modes tried in the fit")->capture_default_str();
  c.ident->add_flag("--fit-fc", c.fit_fc, "fit the filters' cut-off too");
  c.ident->add_option("--out", c.ident_out, "write response.csv, ident.json and plant.yaml (mrac design --from) here");
  c.ident->add_option("--sweep", c.sweep, "Fig. 4: the gain at --sweep-frequency against these amplitudes (V, ascending, "
                                         "comma-separated), a run each");
  c.ident->add_option("--sweep-frequency", c.sweep_frequency, "the sweep's sine (Hz)")->capture_default_str();
  c.ident->add_option("--sweep-cycles", c.sweep_cycles, "the sweep's measured cycles per amplitude")->capture_default_str();
  c.ident->add_option("--sweep-settle", c.sweep_settle, "the sweep's settling before them (s: the creep)")->capture_default_str();
  c.ident->add_option("--wait-timeout", c.wait_s, "give up waiting after this many seconds (0: never)");
  c.wave = l->add_subcommand("wave", "waveform tables played on the stage (operator, with the lease): each axis's "
                                     "table from a file, uploaded, then run");
  c.wave->add_option("--x-table", c.x_table, "FILE: axis x's table (um, one point per line; '#' comments)");
  c.wave->add_option("--y-table", c.y_table, "FILE: axis y's table");
  c.wave->add_option("--z-table", c.z_table, "FILE: axis z's table (a stage of 3 axes)");
  c.wave->add_option("--divider", c.table_divider, "samples per point")->capture_default_str()->check(CLI::Range(1u, 1000000u));
  c.wave->add_option("--repeats", c.table_repeats, "times each table is played (0: until stopped)")
      ->capture_default_str()
      ->check(CLI::Range(0u, 1000000u));
  c.wave->add_flag("--interpolate", c.interpolate, "points joined linearly (else each held)");
  c.wave->add_option("--hold", c.hold_ms, "held after the tables (ms; default 30)");
  c.wave->add_option("--wait-timeout", c.wait_s, "give up waiting after this many seconds (0: never)");
  c.run_stop->add_option("RUN", c.run_name, "runs/{id} or a bare id (default: the active run)");
  c.run_wait = c.run->add_subcommand("wait", "wait for a run's end, with progress; print its summary");
  c.run_wait->add_option("RUN", c.run_name, "runs/{id}, a bare id or runs/latest (default: the latest run)");
  c.run_wait->add_option("--wait-timeout", c.wait_s, "give up after this many seconds (0: never)");
  c.run_show = c.run->add_subcommand("show", "a run and its summary");
  c.run_show->add_option("RUN", c.run_name, "runs/{id}, a bare id or runs/latest (default: the latest run)");
  c.run_list = c.run->add_subcommand("list", "the runs the gateway knows (its run book's too), newest first, filtered");
  add_book_commands(l, c.run, c);
  for (CLI::App* s : {c.scan, c.move, c.ident, c.wave}) add_notes_flags(s, c);
  c.samples = l->add_subcommand("samples", "stream a run's samples to CSV (until its end)");
  c.samples->add_option("RUN", c.run_name, "runs/{id}, a bare id or runs/latest (default: the active run, else the next)");
  c.samples->add_option("--csv", c.csv, "output file")->required();
  c.samples->add_option("--decimate", c.decimate, "every n-th sample")->capture_default_str()->check(CLI::Range(1, 40000));
  c.estimates = l->add_subcommand("estimates", "stream a run's estimates to CSV (until its end)");
  c.estimates->add_option("RUN", c.run_name, "runs/{id}, a bare id or runs/latest");
  c.estimates->add_option("--csv", c.csv, "output file")->required();
  for (CLI::App* s : {c.samples, c.estimates})
    s->add_option("--axis", c.axis, "the stage's axis: x, y (a raster's slow axis) or z (a stage of 3 axes)")
        ->capture_default_str()
        ->check(CLI::IsMember({"x", "y", "z"}));
  c.lease = l->add_subcommand("lease", "the operator lease: one client controls the stage at a time");
  c.lease->require_subcommand(1);
  c.lease->fallthrough();
  c.lease_acquire = c.lease->add_subcommand("acquire", "acquire (prints the lease id)");
  c.lease_acquire->add_option("--ttl", c.ttl, "seconds")->capture_default_str();
  c.lease_renew = c.lease->add_subcommand("renew", "renew");
  c.lease_renew->add_option("LEASE_ID", c.lease_id)->required();
  c.lease_renew->add_option("--ttl", c.ttl, "seconds")->capture_default_str();
  c.lease_release = c.lease->add_subcommand("release", "release");
  c.lease_release->add_option("LEASE_ID", c.lease_id)->required();
  c.lease_break = c.lease->add_subcommand("break", "break whoever holds it (admin)");
  c.lease_break->add_option("--reason", c.reason, "why (audited)");
  c.lease_show = c.lease->add_subcommand("show", "who holds it");
  c.abort = l->add_subcommand("abort", "DAC to safe_u now (any operator, no lease needed)");
  c.clear_fault = l->add_subcommand("clear-fault", "fault -> inactive");
  c.payload = l->add_subcommand("payload", "payload on|off on the twin");
  c.payload->add_option("ON_OFF", c.on_off)->required();
  c.payload->add_option("--at-k", c.at_k, "sample index (0: at once)");
  c.freeze = l->add_subcommand("freeze", "freeze adaptation");
  c.resume = l->add_subcommand("resume", "resume adaptation");
  c.reset = l->add_subcommand("reset-estimator", "back to the run's initial estimate");
  c.record = l->add_subcommand("record", "mrac-recorder's MCAP files: manual recordings, list, status, download");
  c.record->require_subcommand(1);
  c.record->fallthrough();
  c.record_start = c.record->add_subcommand("start", "start a manual recording (operator, with the lease)");
  c.record_start->add_option("--label", c.label, "its name: A-Z a-z 0-9 _ -, at most 48 (default: manual)");
  c.record_stop = c.record->add_subcommand("stop", "stop a manual recording (operator, with the lease)");
  c.record_stop->add_option("--label", c.label, "that label's (default: every manual recording)");
  c.record_list = c.record->add_subcommand("list", "the recordings in the gateway's --recordings directory, newest first");
  c.record_status = c.record->add_subcommand("status", "what mrac-recorder is writing");
  c.record_download = c.record->add_subcommand("download", "download a recording (complete: verified size, atomic)");
  c.record_download->add_option("NAME", c.recording, "recordings/{file} (or the file name)")->required();
  c.record_download->add_option("-o,--output", c.output, "output file (default: the file name, here)");
}

int run_lab(LabCommand& c, std::ostream& out, std::ostream& err) {
  try {
    return dispatch(c, out, err);
  } catch (const Failure& f) {
    err << "mrac lab: " << (f.code == 2 ? "error: " : "") << f.message << "\n";
    return f.code;
  } catch (const std::exception& e) {
    err << "mrac lab: failed: " << e.what() << "\n";
    return 1;
  }
}

}  // namespace nanomrac::cli
