// mrac-plant: the digital twin served over DDS in lockstep (plant_node.hpp), a
// long-running node reset for every run of the loop, until SIGINT/SIGTERM. --config
// gives only the process's settings (dds); the twin's come from the loop's configuration.
#include "plant_node.hpp"
#include "service_main.hpp"

int main(int argc, char** argv) {
  namespace ns = nanomrac::services;
  return ns::daemon_main(
      argc, argv, {"mrac-plant", "mrac-plant — the nanomrac digital twin served over DDS (lockstep, virtual time)", {"mrac-loop"}},
      [](nanomrac::dds::Participant& part, const nanomrac::config::ServiceConfig&) {
        return std::make_unique<ns::PlantNode>(part);
      });
}
