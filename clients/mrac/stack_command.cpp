#include "stack_command.hpp"

#include <chrono>
#include <filesystem>
#include <fstream>
#include <istream>
#include <ostream>
#include <sstream>
#include <stdexcept>
#include <thread>

#include <nlohmann/json.hpp>
#include <signal.h>
#include <cstdlib>
#include <unistd.h>

#include "dds/command_client.hpp"
#include "dds/convert.hpp"
#include "dds/dds.hpp"
#include "dds/security.hpp"
#include "readiness.hpp"
#include "stack/registry.hpp"

namespace nanomrac::cli {

namespace fs = std::filesystem;
using Clock = std::chrono::steady_clock;
using stack::exit_code;
using stack::keeper_of;
using stack::launch_stack;
using stack::process_alive;
using stack::signal_service;
using stack::stack_pids;
using stack::stack_value;
using stack::start_service;
using stack::stop_stack;

void add_stack_command(CLI::App& app, StackCommand& c) {
  c.sub = app.add_subcommand("stack", "the stacks of this machine: up, wait, status, down; DDS domain leases");
  c.sub->require_subcommand(1);
  auto dir = [&](CLI::App* a) { a->add_option("--dir", c.spec.dir, "the stack's folder (logs, pids, env)")->required(); };
  c.up = c.sub->add_subcommand("up", "start a stack's services and wait until it is up");
  dir(c.up);
  c.up->add_option("--services", c.services, "of plant, estimator, recorder, loop, gateway")->capture_default_str();
  c.up->add_option("--config", c.spec.config, "every service's boot configuration (YAML)");
  c.up->add_flag("--configure", c.spec.configure, "the loop comes up configured with --config");
  c.up->add_option("--dds-pki", c.spec.pki, "a deploy/make_dds_pki.sh directory: a closed domain (default: open, loopback)");
  c.up->add_option("--domain", c.spec.domain, "DDS domain id (default: leased from the machine's registry)");
  c.up->add_option("--listen", c.spec.listen, "the gateway's address")->capture_default_str();
  c.up->add_option("--tls-cert", c.spec.tls_cert, "the gateway's certificate");
  c.up->add_option("--tls-key", c.spec.tls_key, "the gateway's key");
  c.up->add_option("--tokens", c.spec.tokens, "the gateway's token file (deploy/make_tokens.sh)");
  c.up->add_option("--recordings", c.spec.recordings, "the recorder's directory (default: DIR/recordings)");
  c.up->add_option("--arg", c.spec.args, "NAME:ARG: one more argument of service NAME (repeat it)");
  c.up->add_option("--netns", c.spec.netns, "NAME:NS: service NAME runs in network namespace NS (ip netns exec)");
  c.up->add_option("--wrap", c.spec.wrap, "NAME:CMD: service NAME runs under CMD (e.g. 'recorder:prlimit --fsize=9000 --')");
  c.up->add_option("--rt-cpu", c.spec.rt_cpu, "the loop's RT thread alone on this CPU, every other thread of the stack on the others");
  c.up->add_option("--compose", c.compose_files, "FILE: a stack of this compose file's services in Docker (repeat it for overrides)");
  c.up->add_option("--project", c.project, "the compose stack's project name (default: COMPOSE_PROJECT_NAME, else nanomrac)");
  c.up->add_flag("--no-wait", c.no_wait, "return once the services are started (wait with mrac stack wait)");
  c.up->add_option("--identity", c.identity, "this command's DDS identity in the PKI")->capture_default_str();
  c.up->add_option("--timeout", c.timeout_s, "seconds to wait until up")->capture_default_str();
  c.start = c.sub->add_subcommand("start", "start one service of the stack of DIR again (it must not run); prints its pid");
  c.start->add_option("NAME", c.name, "plant, estimator, recorder, loop or gateway")->required();
  dir(c.start);
  c.start->add_option("--arg", c.spec.args, "NAME:ARG: instead of the stack's own arguments of NAME (repeat it)");
  c.start->add_option("--listen", c.spec.listen, "the gateway's address (default: the stack's)");
  c.start->add_option("--config", c.spec.config, "its boot configuration (default: the stack's)");
  c.start->add_option("--netns", c.start_netns, "its network namespace (default: the stack's for it)");
  c.start->add_option("--timeout", c.timeout_s, "seconds to wait for the keeper")->capture_default_str();
  c.kill = c.sub->add_subcommand("kill", "signal one service of the stack of DIR (TERM, INT, KILL: until it is gone)");
  c.kill->add_option("NAME", c.name, "plant, estimator, recorder, loop or gateway")->required();
  dir(c.kill);
  c.kill->add_option("--signal", c.signal, "TERM, INT, KILL, STOP, CONT or TSTP")->capture_default_str();
  c.kill->add_option("--timeout", c.timeout_s, "seconds to wait until it is gone")->capture_default_str();
  c.wait = c.sub->add_subcommand("wait", "wait until the stack of DIR is up");
  dir(c.wait);
  c.wait->add_option("--identity", c.identity, "this command's DDS identity in the PKI")->capture_default_str();
  c.wait->add_option("--timeout", c.timeout_s, "seconds")->capture_default_str();
  c.status = c.sub->add_subcommand("status", "the stack of DIR as JSON: exit 0 if every service runs");
  dir(c.status);
  c.down = c.sub->add_subcommand("down", "stop the stack of DIR and check that nothing is left");
  dir(c.down);
  c.down->add_flag("--volumes", c.volumes, "a compose stack: remove its volumes too (its recordings)");
  c.domain = c.sub->add_subcommand("domain", "lease a free DDS domain id: print it, hold it until stdin closes");
  c.domain->add_option("--first", c.first, "lowest id to lease")->capture_default_str();
  c.domain->add_option("--last", c.last, "highest id to lease")->capture_default_str();
  c.held = c.sub->add_subcommand("held", "exit 0 if a stack holds DOMAIN now, 1 if not");
  c.held->add_option("DOMAIN", c.which, "a DDS domain id")->required();
}

namespace {

std::string tail_of(const std::string& path, std::size_t n) {
  std::ifstream f(path);
  std::stringstream ss;
  ss << f.rdbuf();
  const std::string t = ss.str();
  return t.size() > n ? t.substr(t.size() - n) : t;
}

/// Until the stack of `dir` is up (readiness.hpp; the gateway's port file): 0, or 5 having
/// said what it saw (a service that ended, with the end of its log); `unmet` (if given): what
/// was not up (readiness.hpp).
int wait_stack(const std::string& dir, const std::string& identity, double timeout_s, std::ostream& err,
               Unmet* unmet = nullptr) {
  if (!keeper_of(dir)) {
    err << "mrac stack: no stack is up in " << dir << "\n";
    return 5;
  }
  const int domain = std::stoi(stack_value(dir, "domain"));
  const std::string pki = stack_value(dir, "pki");
  // The stack's security, not the caller's (a shell that sourced a lab's env carries one).
  if (pki.empty()) ::unsetenv("NANOMRAC_DDS_SECURITY");
  dds::set_security(pki.empty() ? dds::SecurityFiles{} : dds::security_from_dir(pki, identity));
  const auto pids = stack_pids(dir);
  int answering = 0;
  bool plant = false, estimator = false, recorder = false, loop = false, gateway = false;
  for (const auto& [n, pid] : pids) {
    answering += n != "gateway";
    plant |= n == "plant";
    estimator |= n == "estimator";
    recorder |= n == "recorder";
    loop |= n == "loop";
    gateway |= n == "gateway";
  }
  auto dead = [&]() -> std::string {
    for (const auto& [n, pid] : pids)
      if (!process_alive(pid))
        return "mrac-" + n + " (pid " + std::to_string(pid) + ") ended before the stack was up; the end of its log:\n" +
               tail_of(dir + "/logs/" + n + ".log", 1500);
    return "";
  };
  const auto end = Clock::now() + std::chrono::milliseconds(static_cast<long>(timeout_s * 1000));
  dds::Participant part(domain, "mrac-stack");
  dds::CommandClient client(part, "mrac-stack");
  LoopNeeds needs;
  needs.plant = plant && loop;
  needs.estimator = estimator && loop;
  needs.recorder = recorder && loop;
  if (const int rc = wait_ready("mrac stack", part, client, answering, needs,
                                std::chrono::milliseconds(static_cast<long>(timeout_s * 1000)), err, dead, unmet))
    return rc;
  while (gateway && !fs::exists(dir + "/port")) {
    if (const std::string why = dead(); !why.empty()) {
      err << "mrac stack: " << why << "\n";
      return 5;
    }
    if (Clock::now() > end) {
      err << "mrac stack: the gateway wrote no port file (" << dir << "/port) within " << timeout_s << " s\n";
      return 5;
    }
    std::this_thread::sleep_for(std::chrono::milliseconds(50));
  }
  // The gateway with the loop: up when it serves, by its own status (a managed node: active
  // once it has the loop's status, configuration and run). Its pair with the loop
  // authenticates on its own too (the services answering says nothing of it).
  if (gateway && loop) {
    dds::Reader<msg::NodeStatus> nodes(part, dds::topics::kNodeStatus);
    std::string last = "no status from mrac-gateway";
    msg::NodeStatus n;
    for (;;) {
      if (nodes.take(n, std::chrono::microseconds(50000)) && n.node().to_string() == "mrac-gateway") {
        if (n.state() == msg::STATE_ACTIVE) break;
        last = std::string(dds::to_string(n.state())) + " (" + n.reason().to_string() + ")";
      }
      if (const std::string why = dead(); !why.empty()) {
        err << "mrac stack: " << why << "\n";
        return 5;
      }
      if (Clock::now() > end) {
        err << "mrac stack: mrac-gateway does not serve within " << timeout_s << " s: " << last << "\n";
        if (unmet) unmet->gateway = true;
        return 5;
      }
    }
  }
  return 0;
}

int print_stack_status(const std::string& dir, std::ostream& out) {
  const int k = keeper_of(dir);
  nlohmann::json j{{"dir", dir}, {"up", k != 0}, {"keeper", k}};
  bool all = k != 0;
  if (k) {
    j["domain"] = std::stoi(stack_value(dir, "domain"));
    j["secured"] = !stack_value(dir, "pki").empty();
    j["services"] = nlohmann::json::array();
    for (const auto& [n, pid] : stack_pids(dir)) {
      const bool runs = process_alive(pid);
      all &= runs;
      nlohmann::json sj{{"name", n}, {"pid", pid}, {"runs", runs}};
      if (const int code = exit_code(dir, pid); code >= 0) sj["exit"] = code;
      j["services"].push_back(sj);
    }
  }
  out << j.dump(2) << "\n";
  return all ? 0 : 1;
}

int print_compose_status(const std::string& dir, std::ostream& out) {
  nlohmann::json j{{"dir", dir}, {"placement", "compose"}, {"project", stack_value(dir, "project")}};
  j["services"] = nlohmann::json::array();
  bool all = true, any = false;
  for (const auto& s : stack::compose_services(dir)) {
    nlohmann::json sj{{"name", s.name}, {"container", s.container}, {"pid", s.pid}, {"runs", s.pid > 0},
                      {"state", s.state}, {"health", s.health}, {"restarts", s.restarts}};
    if (s.exit_code >= 0) sj["exit"] = s.exit_code;
    all &= s.pid > 0;
    any |= !s.container.empty();
    j["services"].push_back(sj);
  }
  j["up"] = any;
  out << j.dump(2) << "\n";
  return all ? 0 : 1;
}

int signal_of(const std::string& name) {
  static const std::pair<const char*, int> kSignals[] = {{"TERM", SIGTERM}, {"INT", SIGINT},   {"KILL", SIGKILL},
                                                         {"STOP", SIGSTOP}, {"CONT", SIGCONT}, {"TSTP", SIGTSTP}};
  for (const auto& [n, v] : kSignals)
    if (name == n) return v;
  throw std::invalid_argument("--signal '" + name + "': one of TERM, INT, KILL, STOP, CONT, TSTP");
}

// up --compose: Docker keeps the stack; up means every container healthy (stack/compose.hpp).
int compose_up(StackCommand& c, std::ostream& err) {
  for (const char* o : {"--services", "--config", "--configure", "--dds-pki", "--domain", "--listen", "--tls-cert", "--tls-key",
                        "--tokens", "--recordings", "--arg", "--netns", "--wrap", "--rt-cpu"})
    if (c.up->count(o))
      throw std::invalid_argument(std::string(o) + " with --compose: the compose file says what its services run with");
  stack::ComposeSpec s{fs::absolute(c.spec.dir).lexically_normal().string(), c.compose_files, c.project};
  stack::compose_up(s);
  if (c.no_wait) {
    err << "mrac stack: compose stack started in " << s.dir << " (project " << stack_value(s.dir, "project")
        << "; not awaited: mrac stack wait --dir " << s.dir << ")\n";
    return 0;
  }
  // As for a secured stack of processes (above): not up within half the timeout, the services
  // that run but are not healthy — one side of a pair of participants that never started
  // talking (Fast DDS 2.9, docs/security.md), while the others are — are restarted, at most
  // twice, the last wait with the whole timeout. (CI once saw a compose gateway never hear the
  // loop for 180 s, every other service healthy.)
  std::string seen = stack::compose_wait(s.dir, c.timeout_s / 2);
  for (int again = 1; !seen.empty() && again <= 2; ++again) {
    std::vector<std::string> sides;
    bool others_ready = true;
    for (const auto& sv : stack::compose_services(s.dir)) {
      if (sv.ready()) continue;
      if (sv.state == "running") sides.push_back(sv.name);
      else others_ready = false;  // not running at all: no pair to renew, its log says why
    }
    if (sides.empty() || !others_ready) break;
    std::string names;
    for (const auto& n : sides) names += (names.empty() ? "" : ", ") + n;
    err << "mrac stack: " << seen << "\nmrac stack: not up within " << c.timeout_s / 2 << " s: restarting " << names
        << " (" << again << " of 2)\n";
    for (const auto& n : sides) stack::compose_restart(s.dir, n);
    seen = stack::compose_wait(s.dir, again == 2 ? c.timeout_s : c.timeout_s / 2);
  }
  if (!seen.empty()) {
    err << "mrac stack: " << seen << "\nmrac stack: not up: stopping it again\n" << stack::compose_down(s.dir, false);
    return 5;
  }
  err << "mrac stack: up in " << s.dir << ": compose project " << stack_value(s.dir, "project") << ", "
      << stack_value(s.dir, "services") << " healthy\n";
  return 0;
}

int hold_domain(StackCommand& c, std::istream& in, std::ostream& out) {
  const stack::DomainLease lease = stack::DomainLease::acquire(c.first, c.last);
  out << lease.domain() << std::endl;
  // Held until the holder closes our stdin (it exits, or is done), or until a signal ends
  // us: the kernel frees the lease with our descriptor.
  char buf[256];
  while (in.read(buf, sizeof buf) || in.gcount() > 0) {
  }
  return 0;
}

}  // namespace

int run_stack(StackCommand& c, std::istream& in, std::ostream& out, std::ostream& err) {
  try {
    if (c.held->parsed()) {
      if (c.which < stack::kFirstDomain || c.which > stack::kLastDomain)
        throw std::invalid_argument("DOMAIN " + std::to_string(c.which) + " is out of range [" +
                                    std::to_string(stack::kFirstDomain) + ", " + std::to_string(stack::kLastDomain) + "]");
      return stack::DomainLease::held(c.which) ? 0 : 1;
    }
    if (c.domain->parsed()) return hold_domain(c, in, out);
    if (!(c.timeout_s > 0.0) || c.timeout_s > 3600.0)
      throw std::invalid_argument("--timeout " + std::to_string(c.timeout_s) + " s is out of range (0, 3600]");
    if (c.up->parsed() && !c.compose_files.empty()) return compose_up(c, err);
    if (stack::is_compose(c.spec.dir)) {  // a compose stack: Docker is its keeper
      const std::string& d = c.spec.dir;
      if (c.status->parsed()) return print_compose_status(d, out);
      if (c.wait->parsed()) {
        const std::string seen = stack::compose_wait(d, c.timeout_s);
        if (!seen.empty()) err << "mrac stack: " << seen << "\n";
        return seen.empty() ? 0 : 5;
      }
      if (c.start->parsed()) {
        if (c.start->count("--arg") || c.start->count("--listen") || c.start->count("--config") || c.start->count("--netns"))
          throw std::invalid_argument("mrac stack start in a compose stack takes no --arg, --listen, --config or --netns: the compose file says them");
        out << stack::compose_start(d, c.name, c.timeout_s) << "\n";
        return 0;
      }
      if (c.kill->parsed()) {
        out << stack::compose_signal(d, c.name, signal_of(c.signal), c.timeout_s) << "\n";
        return 0;
      }
      if (c.down->parsed()) {
        const std::string report = stack::compose_down(d, c.volumes);
        err << "mrac stack: down (" << d << "):\n" << report;
        return report.find("left=\n") != std::string::npos ? 0 : 1;
      }
      if (c.up->parsed())
        throw std::invalid_argument("a compose stack is up in " + d + ": mrac stack down --dir " + d + " first");
    }
    if (c.down->parsed() && c.volumes)
      throw std::invalid_argument("--volumes: only for a compose stack (" + c.spec.dir + " holds none)");
    if (c.status->parsed()) return print_stack_status(c.spec.dir, out);
    if (c.down->parsed()) {
      const std::string report = stop_stack(c.spec.dir, 60.0);
      err << "mrac stack: down (" << c.spec.dir << "):\n" << report;
      return report.find("left=\n") != std::string::npos ? 0 : 1;
    }
    if (c.wait->parsed()) return wait_stack(c.spec.dir, c.identity, c.timeout_s, err);
    if (c.start->parsed()) {
      const bool listen_given = c.start->count("--listen") > 0;
      out << start_service(c.spec.dir, c.name, c.spec.args, listen_given ? c.spec.listen : std::string(), c.timeout_s,
                           c.spec.config, c.start_netns)
          << "\n";
      return 0;
    }
    if (c.kill->parsed()) {
      out << signal_service(c.spec.dir, c.name, signal_of(c.signal), c.timeout_s) << "\n";
      return 0;
    }
    // up
    c.spec.services.clear();
    std::istringstream names(c.services);
    for (std::string n; std::getline(names, n, ',');)
      if (!n.empty()) c.spec.services.push_back(n);
    if (c.spec.bin_dir.empty()) c.spec.bin_dir = fs::read_symlink("/proc/self/exe").parent_path().string();
    for (std::string* p : {&c.spec.dir, &c.spec.config, &c.spec.pki, &c.spec.recordings})
      if (!p->empty()) *p = fs::absolute(*p).lexically_normal().string();
    // A secured stack not up within half the time is started again: with DDS Security,
    // Fast DDS 2.9 rarely leaves a pair of participants that never start talking
    // (docs/security.md; the tests' stages and deploy/compose.sh do the same).
    // (A loaded machine here once left a loop and a plant unpaired twice in a row: at most
    // three starts, the last with the whole timeout.)
    // When every service answers and one pair only is missing (the loop and its plant, the
    // loop and its estimator, the recorder and the writers it must read, the gateway and the
    // loop), only that side (the plant, the estimator, the recorder, the gateway) is started
    // again: a new participant, new handshakes, seconds instead of a whole stack.
    const bool secured = !c.spec.pki.empty();
    launch_stack(c.spec);
    if (c.no_wait) {
      err << "mrac stack: started in " << c.spec.dir << ": domain " << stack_value(c.spec.dir, "domain") << ", "
          << c.services << " (not awaited: mrac stack wait --dir " << c.spec.dir << ")\n";
      return 0;
    }
    Unmet unmet;
    int rc = wait_stack(c.spec.dir, c.identity, secured ? c.timeout_s / 2 : c.timeout_s, err, &unmet);
    for (int again = 1; rc != 0 && secured && again <= 2; ++again) {
      const char* side = nullptr;
      if (!unmet.services && unmet.loop.plant + unmet.loop.estimator + unmet.loop.recorder == 1)
        side = unmet.loop.plant ? "plant" : unmet.loop.estimator ? "estimator" : "recorder";
      else if (unmet.gateway)
        side = "gateway";
      err << "mrac stack: the secured stack is not up within " << c.timeout_s / 2 << " s: starting "
          << (side ? std::string("mrac-") + side : std::string("it")) << " again (" << again << " of 2)\n";
      if (side) {
        (void)signal_service(c.spec.dir, side, SIGTERM, 30.0);
        (void)start_service(c.spec.dir, side, {}, std::string(), 30.0);
      } else {
        (void)stop_stack(c.spec.dir, 60.0);
        launch_stack(c.spec);
      }
      rc = wait_stack(c.spec.dir, c.identity, again == 2 ? c.timeout_s : c.timeout_s / 2, err, &unmet);
    }
    if (rc != 0) {
      err << "mrac stack: not up: stopping it again\n";
      try {
        err << stop_stack(c.spec.dir, 60.0);
      } catch (const std::runtime_error& e) {
        err << "mrac stack: " << e.what() << "\n";
      }
      return rc;
    }
    err << "mrac stack: up in " << c.spec.dir << ": domain " << stack_value(c.spec.dir, "domain")
        << (c.spec.pki.empty() ? " (OPEN, loopback)" : " (DDS Security)") << ", " << c.services << "; . "
        << c.spec.dir << "/env\n";
    return 0;
  } catch (const std::invalid_argument& e) {
    err << "mrac stack: " << e.what() << "\n";
    return 2;
  } catch (const std::runtime_error& e) {
    err << "mrac stack: " << e.what() << "\n";
    return 3;
  }
}

}  // namespace nanomrac::cli
