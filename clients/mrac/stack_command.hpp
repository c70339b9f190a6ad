#pragma once
// mrac stack — the stacks of this machine: start, await, inspect and stop a set of
// services as one (stack_launcher.hpp: a keeper process per stack), and the machine's DDS
// domain leases (common/stack/registry.hpp).
//   mrac stack up --dir D [--services plant,estimator,loop] [--config F [--configure]] [--dds-pki P]
//                 [--domain N] [--listen A --tls-cert F --tls-key F --tokens F] [--recordings R]
//                 [--arg NAME:ARG]... [--netns NAME:NS]... [--wrap NAME:CMD]... [--timeout S]
//                 [--rt-cpu N] [--no-wait]
//                                   start them, wait until up (readiness.hpp; the gateway's
//                                   port file), exit 0; 5: not up in time (stopped again,
//                                   saying what was seen), 2: bad input
//   mrac stack up --dir D --compose FILE [--compose FILE]... [--project P] [--timeout S] [--no-wait]
//                                   the services of compose files, Docker their keeper
//                                   (stack/compose.hpp): up -d, then until every container
//                                   is healthy by its own health check (5: not in time, said)
//   mrac stack wait --dir D [--timeout S]   until the stack of D is up (0) or not (5)
//   mrac stack status --dir D       JSON: domain, keeper, each service's pid, whether it
//                                   runs and, if it ended, its exit code; exit 0 all run, 1 not
//   mrac stack start NAME --dir D [--arg NAME:ARG]... [--config F] [--netns NS] [--listen A]
//                                   start service NAME of the stack again (it must not run;
//                                   the keeper starts it, its log appended), or one more
//                                   service: prints its pid
//   mrac stack kill NAME --dir D [--signal S]
//                                   signal one service (TERM by default; KILL, INT, STOP,
//                                   CONT, TSTP); TERM, INT, KILL wait until it is gone
//   mrac stack down --dir D [--volumes]
//                                   stop every service (SIGTERM, SIGKILL after 15 s) and
//                                   check none is left: exit 0, 1 if one is (a compose
//                                   stack: docker-compose down, no container of the project
//                                   left; --volumes: nor its volumes)
// status, wait, start, kill and down work on either kind of stack: the folder says which.
//   mrac stack domain [--first A --last B]
//                                   lease a free DDS domain id, print it on a line of its
//                                   own and hold it until stdin closes (or it is killed):
//                                   how a program in Python or shell holds one (exit 3:
//                                   none free)
//   mrac stack held DOMAIN          exit 0 if a stack holds DOMAIN now, 1 if not
#include <iosfwd>
#include <string>
#include <vector>

#include <CLI/CLI.hpp>

#include "stack/compose.hpp"
#include "stack/launcher.hpp"

namespace nanomrac::cli {

struct StackCommand {
  CLI::App* sub = nullptr;
  CLI::App *up = nullptr, *down = nullptr, *status = nullptr, *wait = nullptr, *domain = nullptr, *held = nullptr,
           *start = nullptr, *kill = nullptr;
  stack::StackSpec spec;
  std::string services = "plant,estimator,loop", identity = "launcher", name, signal = "TERM", start_netns;
  double timeout_s = 60.0;
  std::vector<std::string> compose_files;  // up --compose: a stack of these compose files
  std::string project;                     // up --project: docker-compose's project name
  bool volumes = false;                    // down --volumes (a compose stack)
  bool no_wait = false;  // up: return once the keeper started them (the caller waits its own way)
  int first = 1, last = 232, which = -1;
};
void add_stack_command(CLI::App& app, StackCommand& c);
int run_stack(StackCommand& c, std::istream& in, std::ostream& out, std::ostream& err);

}  // namespace nanomrac::cli
