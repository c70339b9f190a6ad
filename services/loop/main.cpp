// mrac-loop: the hard-real-time loop service, a long-running managed node (loop_node.hpp):
// it starts unconfigured and follows configure / start run / stop / abort / clear fault
// commands over DDS until SIGINT/SIGTERM.
//
//   mrac-loop [--config FILE] [--domain N]          daemon, unconfigured
//   mrac-loop --config FILE --configure             daemon, configured from the file
//   mrac-loop --config FILE --run [--json]          one shot: configure, run the file's
//                                                   experiment, print its summary, exit
//   [--rt-cpu N]                                    the RT thread's CPU (loop.rt.cpu)
// Exit codes: 0 ok, 1 internal error, 2 configuration error, 3 the run ended in fault.
#include <iostream>
#include <sched.h>
#include <thread>

#include "dds/convert.hpp"
#include "loop_node.hpp"
#include "service_main.hpp"

namespace msg = nanomrac::msg;

int main(int argc, char** argv) {
  CLI::App app{"mrac-loop — nanomrac's real-time MRC loop (DAQ: twin in-process or mrac-plant over DDS)"};
  nanomrac::services::CommonArgs args;
  nanomrac::services::add_common(app, args);
  nanomrac::services::add_health(app, args);
  bool configure = false, run = false, json = false;
  app.add_flag("--configure", configure, "apply the file's configuration at start (state inactive)");
  app.add_flag("--run", run, "one shot: configure, run the file's experiment, exit when it ends");
  app.add_flag("--json", json, "with --run: print the run summary as one JSON object on stdout");
  int rt_cpu = -2;  // -2: not given
  app.add_option("--rt-cpu", rt_cpu, "the RT thread's CPU, instead of the file's loop.rt.cpu (-1: leave)")
      ->check(CLI::Range(-1, 1023));
  if (const int rc = nanomrac::services::parse(app, argc, argv); rc >= 0) return rc;
  // A one shot is not restarted: its run would be lost anyway, and its exit code is the answer.
  nanomrac::services::supervise("mrac-loop", !run && nanomrac::services::supervision_wanted(args.no_supervise));
  nanomrac::config::ServiceConfig cfg;
  if (!nanomrac::services::load(args, cfg, "mrac-loop")) return 2;
  if (rt_cpu != -2) cfg.loop.rt.cpu = rt_cpu;  // (a launcher's choice: mrac stack up --rt-cpu)
  if (run) {
    try {
      nanomrac::config::validate_run(cfg, cfg.run);
    } catch (const std::exception& e) {
      spdlog::error("mrac-loop: configuration error: {}", e.what());
      return 2;
    }
  }
  nanomrac::services::install_signal_handlers();
  // Realtime on a chosen CPU: keep every other thread of this process (DDS's own, the
  // publisher, the theta_c reader) off it, so the RT thread has the CPU to itself.
  if (cfg.loop.rt.cpu >= 0) {
    cpu_set_t set;
    CPU_ZERO(&set);
    const int n = static_cast<int>(std::thread::hardware_concurrency());
    for (int c = 0; c < n; ++c)
      if (c != cfg.loop.rt.cpu) CPU_SET(c, &set);
    if (n > 1 && sched_setaffinity(0, sizeof set, &set) != 0)
      spdlog::warn("mrac-loop: could not keep the non-RT threads off CPU {}", cfg.loop.rt.cpu);
  }
  try {
    nanomrac::dds::Participant part(cfg.dds.domain, "mrac-loop", cfg.dds.participant_profile());
    nanomrac::loop::LoopNode node(cfg, part);
    spdlog::info("mrac-loop: domain {}, up ({})", part.domain(), run ? "one shot" : "daemon");
    std::uint64_t id = 0;
    auto local = [&](msg::CommandKind kind) {
      msg::Command c;
      c.request_id(++id);
      c.issuer("mrac-loop --config");
      c.kind(kind);
      if (kind == msg::CMD_CONFIGURE) c.config(nanomrac::dds::to_msg(cfg));
      if (kind == msg::CMD_START_RUN) c.spec(nanomrac::dds::to_msg(cfg.run));
      return *node.handle(c, "local");
    };
    if (configure || run) {
      const msg::CommandReply r = local(msg::CMD_CONFIGURE);
      if (!r.accepted()) {
        spdlog::error("mrac-loop: {}", r.reason().to_string());
        return 2;
      }
    }
    nanomrac::dds::Reader<msg::RunSummary> summaries(part, nanomrac::dds::topics::kRunSummary);
    std::uint64_t one_shot = 0;
    if (run) {
      const msg::CommandReply r = local(msg::CMD_START_RUN);
      if (!r.accepted()) {
        spdlog::error("mrac-loop: {}", r.reason().to_string());
        return 2;
      }
      one_shot = r.run_id();
    }
    msg::RunSummary s;
    bool have = false;
    nanomrac::services::Health health(args, "mrac-loop");
    while (!nanomrac::services::g_stop.load()) {
      node.spin_once(std::chrono::milliseconds(20));
      health.update(node.state(), node.reason());
      if (run && node.state() != msg::STATE_ACTIVE) break;
    }
    node.shutdown();
    if (run) {
      const auto end = std::chrono::steady_clock::now() + std::chrono::seconds(2);
      while (!have && std::chrono::steady_clock::now() < end)
        while (summaries.take(s, std::chrono::microseconds(100000)))
          if (s.run_id() == one_shot) have = true;
      if (json && have) std::cout << nanomrac::dds::to_json(s) << std::endl;
      return have && (s.end() == msg::RUN_END_FAULT || s.end() == msg::RUN_END_ABORTED) ? 3 : 0;
    }
    return 0;
  } catch (const std::exception& e) {
    spdlog::error("mrac-loop: {}", e.what());
    return 1;
  }
}
