#include "stack/compose.hpp"

#include <algorithm>
#include <cerrno>
#include <chrono>
#include <csignal>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <sstream>
#include <stdexcept>
#include <thread>

#include <fcntl.h>
#include <spawn.h>
#include <sys/wait.h>
#include <unistd.h>

#include "stack/environment.hpp"
#include "stack/files.hpp"
#include "stack/launcher.hpp"


namespace nanomrac::stack {

namespace fs = std::filesystem;
using Clock = std::chrono::steady_clock;

namespace {



std::vector<std::string> split(const std::string& s, char sep) {
  std::vector<std::string> out;
  std::istringstream in(s);
  for (std::string x; std::getline(in, x, sep);)
    if (!x.empty()) out.push_back(x);
  return out;
}

// The variables a compose file of this project reads, kept from `up` for every later call
// (a `down` from another shell must name the same image, secrets and subnet).
bool compose_variable(const char* e) {
  return std::strncmp(e, "NANOMRAC_", 9) == 0 || std::strncmp(e, "COMPOSE_", 8) == 0 || std::strncmp(e, "DOCKER=", 7) == 0;
}

struct Result {
  int code = -1;
  std::string out;  // stdout and stderr
};

// Runs `args` (by PATH) with this process's environment, `saved` ("K=V") replacing what it
// has under the same names; its output captured.
Result run(const std::vector<std::string>& args, const std::vector<std::string>& saved = {}) {
  std::vector<std::string> argv_s = args, env_s = environment_with(saved);
  std::vector<char*> argv = c_strings(argv_s), envp = c_strings(env_s);
  int fds[2];
  if (::pipe2(fds, O_CLOEXEC) != 0) throw std::runtime_error(std::string("pipe: ") + std::strerror(errno));
  posix_spawn_file_actions_t fa;
  posix_spawn_file_actions_init(&fa);
  posix_spawn_file_actions_addopen(&fa, STDIN_FILENO, "/dev/null", O_RDONLY, 0);
  posix_spawn_file_actions_adddup2(&fa, fds[1], STDOUT_FILENO);
  posix_spawn_file_actions_adddup2(&fa, fds[1], STDERR_FILENO);
  pid_t pid = 0;
  const int rc = posix_spawnp(&pid, argv[0], &fa, nullptr, argv.data(), envp.data());
  posix_spawn_file_actions_destroy(&fa);
  ::close(fds[1]);
  Result r;
  if (rc != 0) {
    ::close(fds[0]);
    throw std::runtime_error("cannot run " + args[0] + ": " + std::strerror(rc));
  }
  char buf[4096];
  for (ssize_t n; (n = ::read(fds[0], buf, sizeof buf)) > 0 || (n < 0 && errno == EINTR);)
    if (n > 0) r.out.append(buf, static_cast<std::size_t>(n));
  ::close(fds[0]);
  int st = 0;
  while (::waitpid(pid, &st, 0) < 0 && errno == EINTR) {
  }
  r.code = WIFEXITED(st) ? WEXITSTATUS(st) : 128 + WTERMSIG(st);
  return r;
}

std::string tail(const std::string& t, std::size_t n) { return t.size() > n ? t.substr(t.size() - n) : t; }

std::string docker() {
  const char* d = std::getenv("DOCKER");
  return d && *d ? d : "docker";
}

std::vector<std::string> saved_env(const std::string& dir) { return split(read_all(dir + "/compose.env"), '\n'); }

// docker-compose -p PROJECT -f FILE... ARGS, with the variables of `up`.
Result compose(const std::string& dir, const std::vector<std::string>& args) {
  std::vector<std::string> a{"docker-compose", "-p", stack_value(dir, "project")};
  for (const auto& f : split(stack_value(dir, "files"), ':')) a.insert(a.end(), {"-f", f});
  a.insert(a.end(), args.begin(), args.end());
  Result r = run(a, saved_env(dir));
  std::ofstream(dir + "/logs/up.log", std::ios::app) << "$ docker-compose " << [&] {
    std::string s;
    for (const auto& x : args) s += x + " ";
    return s;
  }() << "(exit " << r.code << ")\n" << r.out;
  return r;
}

// The project's containers (all of them, running or not).
std::vector<std::string> containers(const std::string& project) {
  const Result r = run({docker(), "ps", "-aq", "--filter", "label=com.docker.compose.project=" + project});
  if (r.code != 0) throw std::runtime_error("docker ps: exit " + std::to_string(r.code) + ": " + tail(r.out, 400));
  return split(r.out, '\n');
}

ComposeService& service(std::vector<ComposeService>& all, const std::string& dir, const std::string& name) {
  for (auto& s : all)
    if (s.name == name) return s;
  throw std::invalid_argument("the compose stack of " + dir + " has no service '" + name + "' (it has " +
                              stack_value(dir, "services") + ")");
}

}  // namespace

bool is_compose(const std::string& dir) { return stack_value(dir, "placement") == "compose"; }

void compose_up(const ComposeSpec& spec) {
  if (spec.dir.empty()) throw std::invalid_argument("--dir is required (the stack's folder)");
  if (spec.files.empty()) throw std::invalid_argument("--compose: no compose file");
  std::string files;
  for (const auto& f : spec.files) {
    if (!fs::is_regular_file(f)) throw std::invalid_argument("--compose '" + f + "': no such file");
    if (f.find(':') != std::string::npos) throw std::invalid_argument("--compose '" + f + "': a path without ':'");
    if (!files.empty()) files += ':';
    files += fs::absolute(f).lexically_normal().string();
  }
  if (keeper_of(spec.dir))
    throw std::invalid_argument("a stack of processes is up in " + spec.dir + ": mrac stack down --dir " + spec.dir + " first");
  std::string project = spec.project;
  if (project.empty()) {
    const char* p = std::getenv("COMPOSE_PROJECT_NAME");
    project = p && *p ? p : "nanomrac";
  }
  if (project.find_first_not_of("abcdefghijklmnopqrstuvwxyz0123456789_-") != std::string::npos)
    throw std::invalid_argument("--project '" + project + "': lower-case letters, digits, '_' and '-' only (docker-compose's rule)");
  fs::create_directories(spec.dir + "/logs");
  std::error_code ec;
  fs::remove(spec.dir + "/down", ec);
  std::string env;
  for (char** e = environ; *e; ++e)
    if (compose_variable(*e) && !std::strchr(*e, '\n')) env += std::string(*e) + "\n";
  env += "COMPOSE_PROJECT_NAME=" + project + "\n";
  write_file(spec.dir + "/compose.env", env);
  write_file(spec.dir + "/stack", "placement=compose\nproject=" + project + "\nfiles=" + files + "\nservices=\n");
  std::ofstream(spec.dir + "/logs/up.log", std::ios::trunc);
  const Result names = compose(spec.dir, {"config", "--services"});
  if (names.code != 0) throw std::runtime_error("docker-compose config: exit " + std::to_string(names.code) + ": " + tail(names.out, 1500));
  std::string services;
  for (const auto& n : split(names.out, '\n'))
    if (n.find_first_of(" :") == std::string::npos) services += (services.empty() ? "" : ",") + n;  // not a warning line
  write_file(spec.dir + "/stack", "placement=compose\nproject=" + project + "\nfiles=" + files + "\nservices=" + services + "\n");
  const Result up = compose(spec.dir, {"up", "-d", "--no-build", "--remove-orphans"});
  if (up.code != 0) throw std::runtime_error("docker-compose up: exit " + std::to_string(up.code) + ": " + tail(up.out, 1500));
}

std::vector<ComposeService> compose_services(const std::string& dir) {
  if (!is_compose(dir)) throw std::invalid_argument("no compose stack in " + dir + " (mrac stack up --compose FILE)");
  std::vector<ComposeService> all;
  auto named = [](const std::string& n) {
    ComposeService s;
    s.name = n;
    return s;
  };
  for (const auto& n : split(stack_value(dir, "services"), ',')) all.push_back(named(n));
  const auto ids = containers(stack_value(dir, "project"));
  if (ids.empty()) return all;
  std::vector<std::string> a{docker(), "inspect", "-f",
                             "{{index .Config.Labels \"com.docker.compose.service\"}}|{{.Name}}|{{.State.Pid}}|{{.State.Status}}|"
                             "{{.State.ExitCode}}|{{.RestartCount}}|{{if .State.Health}}{{.State.Health.Status}}{{else}}none{{end}}"};
  a.insert(a.end(), ids.begin(), ids.end());
  const Result r = run(a);
  // (A container removed between ps and inspect makes inspect fail for it alone: the others'
  // lines are still there.)
  for (const auto& line : split(r.out, '\n')) {
    const auto f = split(line + "|", '|');
    if (f.size() < 7) continue;
    auto it = std::find_if(all.begin(), all.end(), [&](const ComposeService& s) { return s.name == f[0]; });
    if (it == all.end()) {
      all.push_back(named(f[0]));
      it = all.end() - 1;
    }
    it->container = f[1].empty() || f[1][0] != '/' ? f[1] : f[1].substr(1);  // Docker's names begin with '/'
    it->state = f[3];
    it->pid = it->state == "running" ? std::atoi(f[2].c_str()) : 0;
    it->exit_code = it->state == "running" ? -1 : std::atoi(f[4].c_str());
    it->restarts = std::atoi(f[5].c_str());
    it->health = f[6];
  }
  return all;
}

std::string compose_wait(const std::string& dir, double timeout_s) {
  const auto end = Clock::now() + std::chrono::milliseconds(static_cast<long>(timeout_s * 1000));
  for (;;) {
    const auto all = compose_services(dir);
    if (std::all_of(all.begin(), all.end(), [](const ComposeService& s) { return s.ready(); })) return "";
    if (Clock::now() > end) {
      std::string seen = "not every service ready within " + std::to_string(timeout_s) + " s:";
      for (const auto& s : all)
        seen += " " + s.name + "=" + (s.state.empty() ? "no container" : s.state + "/" + s.health) +
                (s.restarts ? " (" + std::to_string(s.restarts) + " restarts)" : "");
      for (const auto& s : all)
        if (!s.ready() && !s.container.empty()) {
          seen += "\nthe end of " + s.container + "'s log:\n" + tail(run({docker(), "logs", "--tail", "15", s.container}).out, 2000);
          break;
        }
      return seen;
    }
    std::this_thread::sleep_for(std::chrono::milliseconds(500));  // Docker's health checks run every few seconds
  }
}

int compose_signal(const std::string& dir, const std::string& name, int sig, double timeout_s) {
  auto all = compose_services(dir);
  const ComposeService& s = service(all, dir, name);
  if (s.pid <= 0)
    throw std::invalid_argument(name + " does not run (" + (s.state.empty() ? "no container" : s.state) + ")");
  if (::kill(s.pid, sig) != 0) throw std::runtime_error("kill " + std::to_string(s.pid) + ": " + std::strerror(errno));
  if (sig == SIGTERM || sig == SIGINT || sig == SIGKILL) {
    const auto end = Clock::now() + std::chrono::milliseconds(static_cast<long>(timeout_s * 1000));
    while (process_alive(s.pid)) {
      if (Clock::now() > end)
        throw std::runtime_error(name + " (host pid " + std::to_string(s.pid) + ") still runs " + std::to_string(timeout_s) +
                                 " s after the signal");
      std::this_thread::sleep_for(std::chrono::milliseconds(20));
    }
  }
  return s.pid;
}

int compose_start(const std::string& dir, const std::string& name, double timeout_s) {
  {
    auto all = compose_services(dir);
    const ComposeService& s = service(all, dir, name);
    if (s.container.empty()) throw std::invalid_argument(name + " has no container (mrac stack up again)");
    if (s.state == "running" || s.state == "restarting")
      throw std::invalid_argument(name + " runs (" + s.state + ", host pid " + std::to_string(s.pid) + "): stop it first");
  }
  const Result r = compose(dir, {"start", name});
  if (r.code != 0) throw std::runtime_error("docker-compose start " + name + ": exit " + std::to_string(r.code) + ": " + tail(r.out, 800));
  const auto end = Clock::now() + std::chrono::milliseconds(static_cast<long>(timeout_s * 1000));
  for (;;) {
    auto all = compose_services(dir);
    if (const int pid = service(all, dir, name).pid; pid > 0) return pid;
    if (Clock::now() > end) throw std::runtime_error(name + " started but does not run after " + std::to_string(timeout_s) + " s");
    std::this_thread::sleep_for(std::chrono::milliseconds(50));
  }
}

void compose_restart(const std::string& dir, const std::string& name) {
  {
    auto all = compose_services(dir);
    if (service(all, dir, name).container.empty()) throw std::invalid_argument(name + " has no container (mrac stack up again)");
  }
  const Result r = compose(dir, {"restart", name});
  if (r.code != 0) throw std::runtime_error("docker-compose restart " + name + ": exit " + std::to_string(r.code) + ": " + tail(r.out, 800));
}

std::string compose_down(const std::string& dir, bool volumes) {
  if (!is_compose(dir)) throw std::runtime_error("no compose stack in " + dir);
  const std::string project = stack_value(dir, "project");
  const std::size_t before = containers(project).size();
  std::vector<std::string> args{"down", "--remove-orphans"};
  if (volumes) args.push_back("--volumes");
  const Result r = compose(dir, args);
  std::string left;
  for (const auto& c : containers(project)) left += (left.empty() ? "container " : ",") + c;
  if (volumes) {
    const Result v = run({docker(), "volume", "ls", "-q", "--filter", "label=com.docker.compose.project=" + project});
    for (const auto& x : split(v.out, '\n')) left += (left.empty() ? "volume " : ",volume ") + x;
  }
  if (r.code != 0 && left.empty()) left = "docker-compose down: exit " + std::to_string(r.code) + ": " + tail(r.out, 400);
  const std::string report = "stopped=" + std::to_string(before) + "\nkilled=\nleft=" + left + "\n";
  write_file(dir + "/down", report);
  if (left.empty()) {
    std::error_code ec;
    for (const char* f : {"/stack", "/compose.env"}) fs::remove(dir + f, ec);
  }
  return report;
}

}  // namespace nanomrac::stack
