#pragma once
// A stack in Docker: the services of a compose file (deploy/docker-compose.yml), started,
// awaited, inspected, signalled and stopped through the same `mrac stack` commands as a
// stack of processes (launcher.hpp). Docker is the keeper here — its restart policy and
// health checks take the keeper's part — so what this adds is the one interface: `up`
// (docker-compose up -d; the folder remembers the project, its files and its environment),
// `wait` (every service's container running and healthy by its own health check, or a
// report of what was seen), `status` (each service's container, its main process's host pid,
// its state, health, restarts and last exit code, as JSON), `kill` (a signal to that pid:
// a crash as the service would have one, after which Docker's restart policy applies),
// `start` (docker-compose start), `restart` (docker-compose restart: `up` restarts a service
// that runs unhealthy past half its timeout, twice at most), `down` (docker-compose down,
// then nothing of the project may be left: containers, and with `volumes` its volumes).
//
// What preparing a deployment needs — the image, certificates, tokens, the DDS PKI, a
// dockerd — is deploy/compose.sh's; it calls this for the rest.
//
// The folder (--dir) holds:
//   stack        placement=compose, project, files (':'-separated), services (the file's)
//   compose.env  the NANOMRAC_* and COMPOSE_* variables of `up`, for every later call
//   logs/up.log  docker-compose's own output of up, start and down
//   down         after a stop: stopped=N, left= (containers of the project that remain)
// No Fast DDS, no gRPC here.
#include <string>
#include <vector>

namespace nanomrac::stack {

struct ComposeSpec {
  std::string dir;
  std::vector<std::string> files;  // compose files, in order (-f)
  std::string project;             // docker-compose's project (-p); "" COMPOSE_PROJECT_NAME or "nanomrac"
};

/// One service of a compose stack as Docker sees it now.
struct ComposeService {
  std::string name, container;  // container "" when it has none
  int pid = 0;                  // its main process's host pid (0 when not running)
  std::string state;            // Docker's: running, restarting, exited, ... ("" no container)
  std::string health;           // healthy, starting, unhealthy, or "none" (no health check)
  int restarts = 0;             // Docker's restart count
  int exit_code = -1;           // the last exit code, when it has ended
  bool ready() const { return state == "running" && (health == "healthy" || health == "none"); }
};

/// Whether the stack of `dir` is a compose stack (its `stack` file says so).
bool is_compose(const std::string& dir);

/// docker-compose up -d for `s`; writes the folder's files. Throws std::invalid_argument (a
/// missing file, a folder that holds a stack) or std::runtime_error (docker-compose failed:
/// the end of its output).
void compose_up(const ComposeSpec& s);

/// Every service of the compose stack of `dir`, in the file's order.
std::vector<ComposeService> compose_services(const std::string& dir);

/// Until every service of `dir` is ready(): "" — or, after timeout_s, what was seen (each
/// service's state and health, and the end of the log of one that is not ready).
std::string compose_wait(const std::string& dir, double timeout_s);

/// Sends `sig` to the main process of service `name`; for SIGTERM, SIGINT and SIGKILL
/// waits (timeout_s) until that process is gone. Returns its pid. Throws
/// std::invalid_argument (no such service, not running) or std::runtime_error.
int compose_signal(const std::string& dir, const std::string& name, int sig, double timeout_s);

/// docker-compose start `name` (its container must exist and not run); its new pid.
int compose_start(const std::string& dir, const std::string& name, double timeout_s);

/// docker-compose restart `name` (stop: SIGTERM, SIGKILL after 10 s; then start): a new
/// process, so a new DDS participant with new handshakes. Throws std::invalid_argument (no
/// such service, no container) or std::runtime_error (docker-compose failed).
void compose_restart(const std::string& dir, const std::string& name);

/// docker-compose down (--volumes too with `volumes`); the report ("stopped=N\nleft=...\n",
/// left: what of the project remains — nothing, or the failure).
std::string compose_down(const std::string& dir, bool volumes);

}  // namespace nanomrac::stack
