// mrac-estimator: the soft-real-time estimator service, a long-running managed node that
// follows the loop's configuration and runs (estimator_node.hpp) until SIGINT/SIGTERM.
// --config gives only the process's settings (dds); the estimation settings come from
// the loop's configuration.
#include "estimator_node.hpp"
#include "service_main.hpp"

int main(int argc, char** argv) {
  namespace ns = nanomrac::services;
  return ns::daemon_main(
      argc, argv, {"mrac-estimator", "mrac-estimator — nanomrac's adaptive law and theta_p -> theta_c mapping over DDS",
                   {"mrac-loop"}},
      [](nanomrac::dds::Participant& part, const nanomrac::config::ServiceConfig&) {
        return std::make_unique<ns::EstimatorNode>(part, ns::g_stop);
      });
}
