#pragma once
// `mrac ctl`: drive the services over DDS on this host or network (commands and replies
// of loop_node.hpp): configure, start, stop, abort, clear-fault, payload, freeze, resume,
// reset-estimator, status, audit (the gateway's audit trail), record start|stop (mrac-recorder's
// manual recordings), and `run` (configure + start + wait for the summary).
// Exit codes: 0 accepted, 2 bad input, 3 the run ended in fault, 4 refused, 5 no reply.
#include <ostream>
#include <string>

#include <CLI/CLI.hpp>

namespace nanomrac::cli {

struct CtlCommand {
  CLI::App* sub = nullptr;
  CLI::App *configure = nullptr, *start = nullptr, *stop = nullptr, *abort = nullptr, *clear = nullptr;
  CLI::App *payload = nullptr, *freeze = nullptr, *resume = nullptr, *reset = nullptr, *status = nullptr, *run = nullptr, *audit = nullptr;
  CLI::App* wait = nullptr;
  CLI::App *record_start = nullptr, *record_stop = nullptr;
  int domain = -1;
  double timeout_s = 10.0;
  std::string config, experiment, clock, on_off, issuer = "mrac-ctl", label;
  double duration = -1.0;
  bool frozen = false, json = false, no_plant = false, no_estimator = false, recorder = false;
  bool follow = false;  // status: every status as it comes, one JSON object per line
  unsigned long long at_k = 0;
  int services = 0;  // run, wait: services to wait for (0: loop, estimator and the plant if the DAQ is dds)
};

void add_ctl_command(CLI::App& app, CtlCommand& c);
int run_ctl(CtlCommand& c, std::ostream& out, std::ostream& err);

}  // namespace nanomrac::cli
