// mrac-loop: the hard-real-time loop service. Owns the DAQ and the MRC law; takes theta_c
// from mrac-estimator over DDS; publishes sample blocks and its status. See loop.hpp.
#include <iostream>
#include <sched.h>
#include <thread>

#include <nlohmann/json.hpp>

#include "loop.hpp"
#include "service_main.hpp"

int main(int argc, char** argv) {
  CLI::App app{"mrac-loop — nanomrac's real-time MRC loop (DAQ: twin in-process or mrac-plant over DDS)"};
  nanomrac::services::CommonArgs args;
  nanomrac::services::add_common(app, args);
  bool json = false;
  app.add_flag("--json", json, "print the run summary as one JSON object on stdout");
  CLI11_PARSE(app, argc, argv);
  nanomrac::config::ServiceConfig cfg;
  if (!nanomrac::services::load(args, cfg, "mrac-loop")) return 2;
  nanomrac::services::install_signal_handlers();
  // Realtime on a chosen CPU: keep every other thread of this process (DDS's own, the
  // publisher, the theta_c reader) off it, so the RT thread has the CPU to itself.
  if (cfg.loop.clock == nanomrac::config::LoopSettings::Clock::kRealtime && cfg.loop.rt.cpu >= 0) {
    cpu_set_t set;
    CPU_ZERO(&set);
    const int n = static_cast<int>(std::thread::hardware_concurrency());
    for (int c = 0; c < n; ++c)
      if (c != cfg.loop.rt.cpu) CPU_SET(c, &set);
    if (n > 1 && sched_setaffinity(0, sizeof set, &set) != 0)
      spdlog::warn("mrac-loop: could not keep the non-RT threads off CPU {}", cfg.loop.rt.cpu);
  }
  try {
    nanomrac::dds::Participant part(cfg.domain, "mrac-loop", cfg.participant_profile());
    spdlog::info("mrac-loop: domain {}, clock {}, DAQ {}, {} s of {}", part.domain(),
                 nanomrac::config::to_string(cfg.loop.clock),
                 cfg.loop.daq == nanomrac::config::LoopSettings::Daq::kDds ? "mrac-plant (DDS)" : "in-process twin",
                 cfg.sim.experiment.duration_s, cfg.sim.experiment.name);
    nanomrac::dds::Writer<nanomrac::msg::Configuration, nanomrac::msg::ConfigurationPubSubType> config_out(
        part, "nanomrac/config", "state_writer");
    config_out.write(nanomrac::services::to_msg(cfg));
    nanomrac::loop::LoopRunner runner(cfg, part);
    const int rc = runner.run();
    const auto& s = runner.summary();
    nlohmann::json j = {{"samples", s.samples},
                        {"state", s.fault.empty() ? (nanomrac::services::g_stop.load() ? "stopped" : "done") : "fault"},
                        {"fault", s.fault.empty() ? nlohmann::json(nullptr) : nlohmann::json(s.fault)},
                        {"tracking", {{"window", "last second"}, {"rmse_um", s.rmse_um}, {"rmse_rel", s.rmse_rel}, {"max_err_um", s.max_err_um}}},
                        {"theta_c", {{"sequence_in_force", s.theta_applied}, {"refusals", s.theta_refusals}, {"estimator_losses", s.estimator_losses}}},
                        {"overruns", s.overruns},
                        {"late_wakeups_hist", s.late_hist},
                        {"compute_us", {{"p50", s.compute_p50_us}, {"p99", s.compute_p99_us}, {"max", s.compute_max_us}}},
                        {"theta_latency_us", {{"p50", s.theta_latency_p50_us}, {"p99", s.theta_latency_p99_us},
                                              {"definition", "estimator publish -> applied in the RT loop (log2 bins)"}}},
                        {"saturations", s.saturations},
                        {"ring_drops", s.ring_drops}};
    if (json) std::cout << j.dump(2) << std::endl;
    if (!s.fault.empty()) spdlog::error("mrac-loop: fault: {}; DAC driven to {} V", s.fault, cfg.loop.safe_u);
    spdlog::info("mrac-loop: {} samples, RMSE over the last second {:.4f} um ({:.2f} %), theta_c {} in force, {} refused",
                 s.samples, s.rmse_um, 100.0 * s.rmse_rel, s.theta_applied, s.theta_refusals);
    return rc;
  } catch (const std::exception& e) {
    spdlog::error("mrac-loop: {}", e.what());
    return 1;
  }
}
