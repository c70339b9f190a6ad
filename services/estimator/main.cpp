// mrac-estimator: the soft-real-time estimator service, a long-running managed node that
// follows the loop's configuration and runs (estimator_node.hpp) until SIGINT/SIGTERM.
// --config gives only the process's settings (dds); the estimation settings come from
// the loop's configuration.
#include "dds/dds.hpp"
#include "estimator_node.hpp"
#include "service_main.hpp"

int main(int argc, char** argv) {
  CLI::App app{"mrac-estimator — nanomrac's adaptive law and theta_p -> theta_c mapping over DDS"};
  nanomrac::services::CommonArgs args;
  nanomrac::services::add_common(app, args);
  nanomrac::services::add_health(app, args);
  if (const int rc = nanomrac::services::parse(app, argc, argv); rc >= 0) return rc;
  nanomrac::services::supervise("mrac-estimator", nanomrac::services::supervision_wanted(args.no_supervise));
  nanomrac::config::ServiceConfig cfg;
  if (!nanomrac::services::load(args, cfg, "mrac-estimator")) return 2;
  nanomrac::services::install_signal_handlers();
  try {
    nanomrac::dds::Participant part(cfg.dds.domain, "mrac-estimator", cfg.dds.participant_profile());
    nanomrac::services::EstimatorNode node(part, nanomrac::services::g_stop);
    spdlog::info("mrac-estimator: domain {}, up", part.domain());
    nanomrac::services::Health health(args, "mrac-estimator");
    nanomrac::services::Renewal renewal(part, "mrac-estimator", {"mrac-loop"});
    return nanomrac::services::spin_until_stop(node, health, renewal);
  } catch (const std::exception& e) {
    spdlog::error("mrac-estimator: {}", e.what());
    return 1;
  }
}
