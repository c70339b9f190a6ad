#pragma once
// The stack launcher: a keeper process, in a session of its own, that holds the stack's DDS
// domain lease (registry.hpp), starts the services, reaps them (each one's exit code kept),
// and on SIGTERM stops them all (SIGTERM, then SIGKILL after the stop deadline) and checks
// that none is left. The one way the project starts a set of services: `mrac stack`
// (clients/mrac/stack_command.hpp, which adds the readiness wait over DDS), and through it
// deploy/lab.sh, deploy/launch.sh, tests/gateway/stack.py and the namespace tests; the C++
// tests' fixture (tests/support/stage.hpp) runs `mrac stack up` and uses the rest of this
// API in-process. A stack in Docker has the same commands, Docker its keeper (compose.hpp).
//
// A service runs on the host, or in a network namespace (`netns`: `ip netns exec NS`), or
// under a wrapper (`wrap`: e.g. `prlimit --fsize=N --`): both exec the service in place, so
// the pid the keeper holds is the service's. With `rt_cpu`, every service runs under
// `taskset -c` of the other allowed CPUs (exec in place too) and the loop gets `--rt-cpu`: its
// RT thread alone on that CPU (mrac-loop keeps its own other threads off it).
//
// The stack's folder (--dir) holds what the keeper writes, for the launcher and the shell:
//   keeper.pid   the keeper's pid (there while it runs)
//   stack        key=value lines: domain, pki ("" open), services (in start order)
//   pids         the services' pids, one per line, in start order (the gateway last)
//   env          `export NANOMRAC_DOMAIN=...` (and the DDS profiles and the shell identity)
//   logs/NAME.log  each service's output; keeper.log the keeper's own (exits, stops)
//   exits        one line per service that ended: NAME PID CODE (its exit code, 128 + the
//                signal that ended it), in the order they ended
//   down         after a stop: what was stopped, killed, and left (nothing, or a failure)
//   request, reply  `mrac stack start NAME` asks the keeper (SIGUSR1) to start a service
//                that is not running — one of the stack's again, or one more
//                (request.lock: one request at a time)
// No Fast DDS here: the readiness wait (DDS) is stack_command.cpp's.
#include <string>
#include <vector>

namespace nanomrac::stack {

struct StackSpec {
  std::string dir;
  std::vector<std::string> services{"plant", "estimator", "loop"};  // of kStackServices
  std::string config;      // every service's boot configuration (--config FILE); "" none
  bool configure = false;  // the loop comes up configured with it (--configure)
  std::string pki;         // a make_dds_pki.sh directory: secured, each service its identity; "" open
  int domain = -1;         // -1: leased from the machine's registry
  std::string listen = "127.0.0.1:0", tls_cert, tls_key, tokens, recordings;  // gateway, recorder
  std::string bin_dir;     // where the mrac-* programs are (default: beside this mrac)
  std::vector<std::string> args;  // "NAME:ARG": one more argument of service NAME (--arg)
  std::vector<std::string> netns;  // "NAME:NS": service NAME runs in network namespace NS (--netns)
  std::vector<std::string> wrap;   // "NAME:CMD ARG...": service NAME runs under CMD (--wrap)
  int rt_cpu = -1;  // >= 0: the loop's RT thread on this CPU, every other thread of the stack off it (--rt-cpu)
};

/// The CPUs this process may run on (sched_getaffinity), ascending.
std::vector<int> allowed_cpus();

/// The services a stack can have (they start in the order --services gives them).
inline const std::vector<std::string> kStackServices{"plant", "estimator", "recorder", "loop", "gateway"};

/// Checks a spec (names the bad value): throws std::invalid_argument.
void check_spec(const StackSpec& s);

/// Starts the keeper; returns once it has started every service (or failed to, with the
/// reason in the exception: std::runtime_error). The keeper outlives this call.
void launch_stack(const StackSpec& s);

/// Whether process `pid` runs (a zombie does not).
bool process_alive(int pid);

/// The keeper's pid if one runs for `dir`, else 0.
int keeper_of(const std::string& dir);

/// Stops the stack of `dir` (its keeper stops the services) within timeout_s; returns the
/// keeper's `down` report. Throws std::runtime_error when no keeper runs or it does not end.
std::string stop_stack(const std::string& dir, double timeout_s);

/// key=value lines of `dir`/stack ("" for a missing key).
std::string stack_value(const std::string& dir, const std::string& key);

/// (name, pid) of `dir`/pids, in start order.
std::vector<std::pair<std::string, int>> stack_pids(const std::string& dir);

/// The exit code the keeper of `dir` saw for `pid` (CODE of `dir`/exits: the exit status, or
/// 128 + the signal), or -1 if it has not seen it end.
int exit_code(const std::string& dir, int pid);

/// Has the keeper of `dir` start service `name` (one of the stack's that is not running, or
/// one of kStackServices the stack does not have yet) with `args` ("NAME:ARG" as
/// StackSpec::args; empty: the stack's own), `config` ("" the stack's), in network namespace
/// `netns` ("" the stack's for it) and, for the gateway, `listen` ("" the stack's); returns
/// its pid. Throws std::invalid_argument (a
/// bad name, a service that runs) or std::runtime_error (no keeper, no answer in
/// timeout_s), naming the reason.
int start_service(const std::string& dir, const std::string& name, const std::vector<std::string>& args,
                  const std::string& listen, double timeout_s, const std::string& config = "",
                  const std::string& netns = "");

/// Sends `sig` to service `name` of the stack of `dir`; for SIGTERM, SIGINT and SIGKILL
/// waits (timeout_s) until the keeper reaped it. Returns its pid. Throws as start_service.
int signal_service(const std::string& dir, const std::string& name, int sig, double timeout_s);

}  // namespace nanomrac::stack
