// mrac-plant: the digital twin served over DDS in lockstep (plant_node.hpp), a
// long-running node reset for every run of the loop, until SIGINT/SIGTERM. --config
// gives only the process's settings (dds); the twin's come from the loop's configuration.
#include "dds/dds.hpp"
#include "plant_node.hpp"
#include "service_main.hpp"

int main(int argc, char** argv) {
  CLI::App app{"mrac-plant — the nanomrac digital twin served over DDS (lockstep, virtual time)"};
  nanomrac::services::CommonArgs args;
  nanomrac::services::add_common(app, args);
  nanomrac::services::add_health(app, args);
  if (const int rc = nanomrac::services::parse(app, argc, argv); rc >= 0) return rc;
  nanomrac::services::supervise("mrac-plant", nanomrac::services::supervision_wanted(args.no_supervise));
  nanomrac::config::ServiceConfig cfg;
  if (!nanomrac::services::load(args, cfg, "mrac-plant")) return 2;
  nanomrac::services::install_signal_handlers();
  try {
    nanomrac::dds::Participant part(cfg.dds.domain, "mrac-plant", cfg.dds.participant_profile());
    nanomrac::services::PlantNode node(part);
    spdlog::info("mrac-plant: domain {}, up", part.domain());
    nanomrac::services::Health health(args, "mrac-plant");
    nanomrac::services::Renewal renewal(part, "mrac-plant", {"mrac-loop"});
    return nanomrac::services::spin_until_stop(node, health, renewal);
  } catch (const std::exception& e) {
    spdlog::error("mrac-plant: {}", e.what());
    return 1;
  }
}
