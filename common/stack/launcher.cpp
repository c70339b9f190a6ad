#include "stack/launcher.hpp"

#include <algorithm>
#include <cerrno>
#include <chrono>
#include <csignal>
#include <cstdio>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <map>
#include <optional>
#include <sstream>
#include <stdexcept>
#include <thread>

#include <fcntl.h>
#include <sched.h>
#include <spawn.h>
#include <sys/file.h>
#include <sys/wait.h>
#include <unistd.h>

#include "stack/environment.hpp"
#include "stack/files.hpp"
#include "stack/registry.hpp"


namespace nanomrac::stack {

namespace fs = std::filesystem;
using Clock = std::chrono::steady_clock;

namespace {



// The value of `name`'s "NAME:VALUE" entry in `list` ("" none; check_spec allows one).
std::string value_of(const std::vector<std::string>& list, const std::string& name) {
  for (const auto& x : list)
    if (x.rfind(name + ":", 0) == 0) return x.substr(name.size() + 1);
  return "";
}

// The arguments of service `name` in stack `s`: its namespace's or wrapper's command first
// (both exec the service in place), then the service and its own arguments.
std::vector<std::string> service_args(const StackSpec& s, const std::string& name) {
  std::vector<std::string> a;
  if (const std::string ns = value_of(s.netns, name); !ns.empty()) a = {"ip", "netns", "exec", ns};
  if (s.rt_cpu >= 0) {
    std::string others;
    for (int c : allowed_cpus())
      if (c != s.rt_cpu) others += (others.empty() ? "" : ",") + std::to_string(c);
    a.insert(a.end(), {"taskset", "-c", others});
  }
  std::istringstream wrap(value_of(s.wrap, name));
  for (std::string w; wrap >> w;) a.push_back(w);
  a.push_back(s.bin_dir + "/mrac-" + name);
  if (name == "loop" && s.rt_cpu >= 0) a.insert(a.end(), {"--rt-cpu", std::to_string(s.rt_cpu)});
  const auto extra = [&] {
    for (const auto& x : s.args)
      if (x.rfind(name + ":", 0) == 0) a.push_back(x.substr(name.size() + 1));
  };
  if (!s.config.empty()) a.insert(a.end(), {"--config", s.config});
  if (name == "loop" && s.configure) a.push_back("--configure");
  if (name == "recorder") a.insert(a.end(), {"--dir", s.recordings.empty() ? s.dir + "/recordings" : s.recordings});
  if (name == "gateway") {
    a.insert(a.end(), {"--listen", s.listen, "--port-file", s.dir + "/port", "--tls-cert", s.tls_cert, "--tls-key",
                       s.tls_key, "--tokens", s.tokens, "--state-dir", s.dir + "/gateway-book"});
    if (!s.recordings.empty()) a.insert(a.end(), {"--recordings", s.recordings});
  }
  extra();
  return a;
}

// The environment of service `name` in stack `s` on `domain`: the stack's domain and the
// service's identity ("" for an open stack: no identity inherited from the caller's
// environment either).
std::vector<std::string> service_env(const StackSpec& s, const std::string& name, int domain) {
  return {"NANOMRAC_DOMAIN=" + std::to_string(domain),
          "NANOMRAC_DDS_SECURITY=" + (s.pki.empty() ? std::string() : s.pki + ":" + name)};
}

// posix_spawn with the keeper's environment plus `extra`, output to `log`; the pid.
int spawn(const std::vector<std::string>& args, const std::vector<std::string>& extra, const std::string& log,
          bool append = false) {
  // `extra` replaces what the keeper inherited under the same names (environment.hpp).
  std::vector<std::string> argv_s = args, env_s = environment_with(extra);
  std::vector<char*> argv = c_strings(argv_s), envp = c_strings(env_s);
  // The keeper blocks the signals it waits for: a service starts with none blocked and the
  // default actions.
  posix_spawnattr_t at;
  posix_spawnattr_init(&at);
  sigset_t none, defaults;
  sigemptyset(&none);
  sigemptyset(&defaults);
  for (int sig : {SIGTERM, SIGINT, SIGHUP, SIGCHLD, SIGPIPE}) sigaddset(&defaults, sig);
  posix_spawnattr_setsigmask(&at, &none);
  posix_spawnattr_setsigdefault(&at, &defaults);
  posix_spawnattr_setflags(&at, POSIX_SPAWN_SETSIGMASK | POSIX_SPAWN_SETSIGDEF);
  posix_spawn_file_actions_t fa;
  posix_spawn_file_actions_init(&fa);
  posix_spawn_file_actions_addopen(&fa, STDIN_FILENO, "/dev/null", O_RDONLY, 0);
  posix_spawn_file_actions_addopen(&fa, STDOUT_FILENO, log.c_str(), O_WRONLY | O_CREAT | (append ? O_APPEND : O_TRUNC),
                                   0644);
  posix_spawn_file_actions_adddup2(&fa, STDOUT_FILENO, STDERR_FILENO);
  pid_t pid = 0;
  const int rc = posix_spawnp(&pid, argv[0], &fa, &at, argv.data(), envp.data());  // `ip`, a wrapper: by PATH
  posix_spawn_file_actions_destroy(&fa);
  posix_spawnattr_destroy(&at);
  if (rc != 0) throw std::runtime_error("cannot start " + args[0] + ": " + std::strerror(rc));
  return pid;
}


// The keeper's state: the stack, its services (name, pid) in start order, those still
// running, the domain (leased when the stack names none) and the keeper's log.
struct Keeper {
  explicit Keeper(const StackSpec& spec) : s(spec), log(spec.dir + "/logs/keeper.log"), domain(spec.domain) {}
  const StackSpec& s;
  std::ofstream log;  // each `up` starts fresh logs
  std::vector<std::pair<std::string, int>> procs;
  std::map<int, std::string> running;
  std::string exits;  // `exits`' lines
  std::optional<stack::DomainLease> lease;
  int domain;

  void say(const std::string& m) { log << m << std::endl; }
  // Starts every service and writes the stack's files; says "ok" or the error on ready_fd
  // (then kills what it started and exits 1).
  void start_all(int ready_fd) {
    try {
      if (domain < 0) {
        lease.emplace(stack::DomainLease::acquire());
        domain = lease->domain();
      }
      std::string names, pids;
      for (const auto& n : s.services) {
        procs.emplace_back(n, spawn(service_args(s, n), service_env(s, n, domain), s.dir + "/logs/" + n + ".log"));
        names += (names.empty() ? "" : ",") + n;
        pids += std::to_string(procs.back().second) + "\n";
        say("started mrac-" + n + " (pid " + std::to_string(procs.back().second) + ")");
      }
      write_file(s.dir + "/stack", "domain=" + std::to_string(domain) + "\npki=" + s.pki + "\nservices=" + names + "\n");
      write_file(s.dir + "/pids", pids);
      std::string env = "export NANOMRAC_DOMAIN=" + std::to_string(domain) + "\n";
      // The shell's identity, or none for an open stack (empty: a value left in the user's
      // shell from a closed stack would otherwise stay).
      env += "export NANOMRAC_DDS_SECURITY=" + (s.pki.empty() ? std::string() : s.pki + ":shell") + "\n";
      if (const char* p = std::getenv("NANOMRAC_DDS_PROFILES")) env += std::string("export NANOMRAC_DDS_PROFILES=") + p + "\n";
      write_file(s.dir + "/env", env);
      write_file(s.dir + "/keeper.pid", std::to_string(::getpid()) + "\n");
      (void)!::write(ready_fd, "ok\n", 3);
    } catch (const std::exception& e) {
      const std::string m = std::string("error: ") + e.what() + "\n";
      (void)!::write(ready_fd, m.data(), m.size());
      for (auto& [n, pid] : procs) ::kill(pid, SIGKILL);
      for (auto& [n, pid] : procs) ::waitpid(pid, nullptr, 0);
      ::_exit(1);
    }
    ::close(ready_fd);
    for (auto& [n, pid] : procs) running[pid] = n;
  }

  void reap() {
    int st = 0;
    for (pid_t p; (p = ::waitpid(-1, &st, WNOHANG)) > 0;) {
      const auto it = running.find(p);
      if (it == running.end()) continue;
      say("mrac-" + it->second + " (pid " + std::to_string(p) + ") ended: " +
          (WIFEXITED(st) ? "exit " + std::to_string(WEXITSTATUS(st)) : "signal " + std::to_string(WTERMSIG(st))));
      const int code = WIFEXITED(st) ? WEXITSTATUS(st) : 128 + WTERMSIG(st);
      exits += it->second + " " + std::to_string(p) + " " + std::to_string(code) + "\n";
      write_file(s.dir + "/exits", exits);
      running.erase(it);
    }
  }

  // `mrac stack start NAME`: `request` holds "start NAME", then "listen ADDR", "config FILE",
  // "netns NS" and "arg X" lines (any arg replaces the stack's own for NAME); the answer in `reply`:
  // "ok PID" or "error WHY". A service the stack does not have yet is added to it (last in
  // the start order: stopped first).
  void serve() {
    std::istringstream in(read_all(s.dir + "/request"));
    std::string verb, name, line;
    in >> verb >> name;
    StackSpec t = s;
    bool own_args = false;
    std::getline(in, line);
    while (std::getline(in, line)) {
      if (line.rfind("listen ", 0) == 0) t.listen = line.substr(7);
      if (line.rfind("config ", 0) == 0) t.config = line.substr(7);
      if (line.rfind("netns ", 0) == 0) {
        t.netns.erase(std::remove_if(t.netns.begin(), t.netns.end(), [&](const std::string& x) { return x.rfind(name + ":", 0) == 0; }),
                      t.netns.end());
        t.netns.push_back(name + ":" + line.substr(6));
      }
      if (line.rfind("arg ", 0) == 0) {
        if (!own_args) t.args.clear();
        own_args = true;
        t.args.push_back(name + ":" + line.substr(4));
      }
    }
    std::string answer;
    auto at = std::find_if(procs.begin(), procs.end(), [&](const auto& p) { return p.first == name; });
    const bool known = std::find(kStackServices.begin(), kStackServices.end(), name) != kStackServices.end();
    if (verb != "start") {
      answer = "error: unknown request '" + verb + "'";
    } else if (!known) {
      answer = "error: unknown service '" + name + "' (plant, estimator, recorder, loop, gateway)";
    } else if (at == procs.end() && name == "gateway" && (s.tls_cert.empty() || s.tls_key.empty() || s.tokens.empty())) {
      answer = "error: this stack has no gateway, and no --tls-cert, --tls-key and --tokens to start one with";
    } else if (at != procs.end() && running.count(at->second)) {
      answer = "error: mrac-" + name + " runs (pid " + std::to_string(at->second) + "): stop it first";
    } else {
      try {
        if (name == "gateway") fs::remove(s.dir + "/port");
        const bool again = at != procs.end();
        const std::string log_file = s.dir + "/logs/" + name + ".log";
        if (again) std::ofstream(log_file, std::ios::app) << "\n--- started again by mrac stack start ---\n";
        // One log per service, across its starts: the new process appends to it.
        const int pid = spawn(service_args(t, name), service_env(s, name, domain), log_file, /*append=*/true);
        if (!again) {
          procs.emplace_back(name, pid);
          at = procs.end() - 1;
        }
        at->second = pid;
        running[pid] = name;
        std::string names, pids;
        for (const auto& [n, p] : procs) {
          names += (names.empty() ? "" : ",") + n;
          pids += std::to_string(p) + "\n";
        }
        write_file(s.dir + "/pids", pids);
        if (!again)
          write_file(s.dir + "/stack", "domain=" + std::to_string(domain) + "\npki=" + s.pki + "\nservices=" + names + "\n");
        say("started mrac-" + name + (again ? " again" : ", one more service of the stack,") + " (pid " +
            std::to_string(pid) + ")");
        answer = "ok " + std::to_string(at->second);
      } catch (const std::exception& e) {
        answer = std::string("error: ") + e.what();
      }
    }
    write_file(s.dir + "/reply", answer + "\n");
  }

  // Stop: the services in reverse start order get SIGTERM; what is left after the stop
  // deadline (15 s) gets SIGKILL; every pid must then be gone.
  [[noreturn]] void stop_all() {
    say("stopping " + std::to_string(running.size()) + " services");
    for (auto it = procs.rbegin(); it != procs.rend(); ++it)
      if (running.count(it->second)) ::kill(it->second, SIGTERM);
    const auto deadline = Clock::now() + std::chrono::seconds(15);
    while (!running.empty() && Clock::now() < deadline) {
      std::this_thread::sleep_for(std::chrono::milliseconds(50));
      reap();
    }
    std::string killed;
    for (auto& [pid, n] : running) {
      ::kill(pid, SIGKILL);
      killed += (killed.empty() ? "" : ",") + n;
    }
    for (auto& [pid, n] : running) ::waitpid(pid, nullptr, 0);
    std::string left;
    for (auto& [n, pid] : procs)
      if (process_alive(pid)) left += (left.empty() ? "" : ",") + n;
    write_file(s.dir + "/down", "stopped=" + std::to_string(procs.size()) + "\nkilled=" + killed + "\nleft=" + left + "\n");
    say("down: " + std::to_string(procs.size()) + " stopped" + (killed.empty() ? "" : ", killed after the deadline: " + killed) +
        (left.empty() ? ", none left" : ", STILL RUNNING: " + left));
    std::error_code ec;
    for (const char* f : {"/keeper.pid", "/pids", "/env", "/stack"}) fs::remove(s.dir + f, ec);
    ::_exit(left.empty() ? 0 : 1);
  }
};

// The keeper: starts the services, reaps them, stops them on SIGTERM/SIGINT. Never returns.
[[noreturn]] void keep(const StackSpec& s, int ready_fd) {
  ::setsid();
  // Nothing of the caller's: a caller reading our stdout to its end must not wait for us.
  const int null = ::open("/dev/null", O_RDWR);
  for (int fd : {STDIN_FILENO, STDOUT_FILENO, STDERR_FILENO}) ::dup2(null, fd);
  if (null > STDERR_FILENO) ::close(null);
  sigset_t set;
  sigemptyset(&set);
  for (int sig : {SIGTERM, SIGINT, SIGHUP, SIGCHLD, SIGUSR1}) sigaddset(&set, sig);
  ::sigprocmask(SIG_BLOCK, &set, nullptr);  // taken by sigtimedwait below
  Keeper k(s);
  k.start_all(ready_fd);
  for (;;) {  // until asked to stop (the services may end on their own: said in keeper.log)
    const timespec tick{1, 0};
    const int sig = ::sigtimedwait(&set, nullptr, &tick);
    k.reap();
    if (sig == SIGUSR1) k.serve();
    if (sig == SIGTERM || sig == SIGINT || sig == SIGHUP) break;
  }
  k.stop_all();
}

}  // namespace

std::vector<int> allowed_cpus() {
  cpu_set_t set;
  CPU_ZERO(&set);
  std::vector<int> out;
  if (::sched_getaffinity(0, sizeof set, &set) != 0) return out;
  for (int c = 0; c < CPU_SETSIZE; ++c)
    if (CPU_ISSET(c, &set)) out.push_back(c);
  return out;
}

bool process_alive(int pid) {
  if (pid <= 0 || (::kill(pid, 0) != 0 && errno != EPERM)) return false;
  // A zombie has ended: the keeper's parent is init, which may reap it late (it answered
  // kill(pid, 0) for a minute here, and `down` waited for it).
  std::ifstream f("/proc/" + std::to_string(pid) + "/stat");
  std::string stat;
  std::getline(f, stat);
  const auto paren = stat.rfind(')');
  return !(paren != std::string::npos && paren + 2 < stat.size() && stat[paren + 2] == 'Z');
}

void check_spec(const StackSpec& s) {
  if (s.dir.empty()) throw std::invalid_argument("--dir is required (the stack's folder)");
  if (s.services.empty()) throw std::invalid_argument("--services is empty");
  for (const auto& n : s.services)
    if (std::find(kStackServices.begin(), kStackServices.end(), n) == kStackServices.end())
      throw std::invalid_argument("--services: unknown service '" + n + "' (plant, estimator, recorder, loop, gateway)");
  for (std::size_t i = 0; i < s.services.size(); ++i)
    if (std::count(s.services.begin(), s.services.end(), s.services[i]) > 1)
      throw std::invalid_argument("--services: '" + s.services[i] + "' twice");
  for (const auto& a : s.args) {
    const auto colon = a.find(':');
    const std::string n = a.substr(0, colon);
    if (colon == std::string::npos || colon + 1 == a.size())
      throw std::invalid_argument("--arg '" + a + "': NAME:ARG (e.g. recorder:--no-sync)");
    if (std::find(s.services.begin(), s.services.end(), n) == s.services.end())
      throw std::invalid_argument("--arg '" + a + "': '" + n + "' is not one of --services");
  }
  if (s.domain != -1 && (s.domain < 0 || s.domain > 232))
    throw std::invalid_argument("--domain " + std::to_string(s.domain) + " is out of range [0, 232]");
  const bool gw = std::find(s.services.begin(), s.services.end(), "gateway") != s.services.end();
  if (gw && (s.tls_cert.empty() || s.tls_key.empty() || s.tokens.empty()))
    throw std::invalid_argument("the gateway needs --tls-cert, --tls-key and --tokens");
  if (!s.pki.empty() && !fs::is_directory(s.pki)) throw std::invalid_argument("--dds-pki '" + s.pki + "' is not a directory");
  if (!s.config.empty() && !fs::is_regular_file(s.config)) throw std::invalid_argument("--config '" + s.config + "': no such file");
  if (s.configure && s.config.empty()) throw std::invalid_argument("--configure needs --config");
  if (s.rt_cpu != -1) {
    const auto cpus = allowed_cpus();
    std::string list;
    for (int c : cpus) list += (list.empty() ? "" : ",") + std::to_string(c);
    if (std::find(cpus.begin(), cpus.end(), s.rt_cpu) == cpus.end())
      throw std::invalid_argument("--rt-cpu " + std::to_string(s.rt_cpu) + " is not one of this process's CPUs (" + list + ")");
    if (cpus.size() < 2)
      throw std::invalid_argument("--rt-cpu " + std::to_string(s.rt_cpu) + ": a CPU of its own for the loop needs another for the rest, and this process may run on " + list + " only");
    if (std::find(s.services.begin(), s.services.end(), "loop") == s.services.end())
      throw std::invalid_argument("--rt-cpu " + std::to_string(s.rt_cpu) + ": the stack has no loop");
  }
  // --netns NAME:NS and --wrap NAME:CMD: once per service of the stack, NS a namespace of
  // `ip netns` (a missing one would be a service that exits at once).
  for (const auto* list : {&s.netns, &s.wrap}) {
    const std::string flag = list == &s.netns ? "--netns" : "--wrap";
    for (const auto& a : *list) {
      const auto colon = a.find(':');
      const std::string n = a.substr(0, colon);
      if (colon == std::string::npos || colon + 1 == a.size())
        throw std::invalid_argument(flag + " '" + a + "': NAME:" + (list == &s.netns ? "NAMESPACE" : "COMMAND"));
      if (std::find(kStackServices.begin(), kStackServices.end(), n) == kStackServices.end())
        throw std::invalid_argument(flag + " '" + a + "': unknown service '" + n + "' (plant, estimator, recorder, loop, gateway)");
      if (std::count_if(list->begin(), list->end(), [&](const std::string& x) { return x.rfind(n + ":", 0) == 0; }) > 1)
        throw std::invalid_argument(flag + " '" + a + "': a second " + flag + " for " + n);
      if (list == &s.netns && !fs::exists("/run/netns/" + a.substr(colon + 1)))
        throw std::invalid_argument("--netns '" + a + "': no network namespace '" + a.substr(colon + 1) +
                                    "' (ip netns list)");
    }
  }
}

int keeper_of(const std::string& dir) {
  const std::string text = read_all(dir + "/keeper.pid");
  const int pid = text.empty() ? 0 : std::atoi(text.c_str());
  return process_alive(pid) ? pid : 0;
}

void launch_stack(const StackSpec& s) {
  check_spec(s);
  if (const int k = keeper_of(s.dir))
    throw std::runtime_error("a stack is already up in " + s.dir + " (keeper pid " + std::to_string(k) +
                             "): mrac stack down --dir " + s.dir + " first");
  fs::create_directories(s.dir + "/logs");
  std::error_code ec;
  fs::remove(s.dir + "/down", ec);
  fs::remove(s.dir + "/port", ec);
  fs::remove(s.dir + "/exits", ec);
  int fds[2];  // close-on-exec: the services must not hold the keeper's answer open
  if (::pipe2(fds, O_CLOEXEC) != 0) throw std::runtime_error(std::string("pipe: ") + std::strerror(errno));
  std::fflush(nullptr);
  const pid_t pid = ::fork();
  if (pid < 0) throw std::runtime_error(std::string("fork: ") + std::strerror(errno));
  if (pid == 0) {
    ::close(fds[0]);
    // The keeper's own grandchild-free session: it outlives this command.
    if (::fork() != 0) ::_exit(0);
    keep(s, fds[1]);
  }
  ::close(fds[1]);
  ::waitpid(pid, nullptr, 0);
  std::string answer;
  char buf[512];
  for (ssize_t n; (n = ::read(fds[0], buf, sizeof buf)) > 0;) answer.append(buf, static_cast<std::size_t>(n));
  ::close(fds[0]);
  if (answer.rfind("ok", 0) != 0)
    throw std::runtime_error("the stack did not start: " + (answer.empty() ? std::string("the keeper died") : answer));
}

std::string stop_stack(const std::string& dir, double timeout_s) {
  const int k = keeper_of(dir);
  if (!k) throw std::runtime_error("no stack is up in " + dir + " (no live keeper.pid)");
  ::kill(k, SIGTERM);
  const auto end = Clock::now() + std::chrono::milliseconds(static_cast<long>(timeout_s * 1000));
  while (process_alive(k)) {
    if (Clock::now() > end)
      throw std::runtime_error("the keeper (pid " + std::to_string(k) + ") did not end within " +
                               std::to_string(timeout_s) + " s; " + dir + "/logs/keeper.log says why");
    std::this_thread::sleep_for(std::chrono::milliseconds(50));
  }
  return read_all(dir + "/down");
}

std::string stack_value(const std::string& dir, const std::string& key) {
  std::istringstream in(read_all(dir + "/stack"));
  for (std::string line; std::getline(in, line);)
    if (line.rfind(key + "=", 0) == 0) return line.substr(key.size() + 1);
  return "";
}

int exit_code(const std::string& dir, int pid) {
  std::istringstream in(read_all(dir + "/exits"));
  std::string n;
  int p = 0, code = -1;
  while (in >> n >> p >> code)
    if (p == pid) return code;
  return -1;
}

int start_service(const std::string& dir, const std::string& name, const std::vector<std::string>& args,
                  const std::string& listen, double timeout_s, const std::string& config, const std::string& netns) {
  if (std::find(kStackServices.begin(), kStackServices.end(), name) == kStackServices.end())
    throw std::invalid_argument("unknown service '" + name + "' (plant, estimator, recorder, loop, gateway)");
  const int k = keeper_of(dir);
  if (!k) throw std::runtime_error("no stack is up in " + dir + " (no live keeper.pid)");
  std::string req = "start " + name + "\n";
  if (!listen.empty()) req += "listen " + listen + "\n";
  if (!config.empty()) {
    if (!fs::is_regular_file(config)) throw std::invalid_argument("--config '" + config + "': no such file");
    req += "config " + fs::absolute(config).lexically_normal().string() + "\n";
  }
  if (!netns.empty()) {
    if (!fs::exists("/run/netns/" + netns))
      throw std::invalid_argument("--netns '" + netns + "': no network namespace '" + netns + "' (ip netns list)");
    req += "netns " + netns + "\n";
  }
  for (const auto& a : args) {
    if (a.rfind(name + ":", 0) != 0)
      throw std::invalid_argument("--arg '" + a + "' is not of " + name + " (NAME:ARG)");
    req += "arg " + a.substr(name.size() + 1) + "\n";
  }
  // One request at a time (two starts at once would overwrite each other's request).
  const int lock = ::open((dir + "/request.lock").c_str(), O_RDWR | O_CREAT | O_CLOEXEC, 0644);
  if (lock < 0 || ::flock(lock, LOCK_EX) != 0)
    throw std::runtime_error("cannot lock " + dir + "/request.lock: " + std::strerror(errno));
  struct Unlock {
    int fd;
    ~Unlock() { ::close(fd); }
  } unlock{lock};
  std::error_code ec;
  fs::remove(dir + "/reply", ec);
  write_file(dir + "/request", req);
  ::kill(k, SIGUSR1);
  const auto end = Clock::now() + std::chrono::milliseconds(static_cast<long>(timeout_s * 1000));
  while (!fs::exists(dir + "/reply")) {
    if (Clock::now() > end || !process_alive(k))
      throw std::runtime_error("the keeper (pid " + std::to_string(k) + ") did not answer within " +
                               std::to_string(timeout_s) + " s; " + dir + "/logs/keeper.log says why");
    std::this_thread::sleep_for(std::chrono::milliseconds(10));
  }
  const std::string reply = read_all(dir + "/reply");
  fs::remove(dir + "/reply", ec);
  fs::remove(dir + "/request", ec);
  if (reply.rfind("ok ", 0) != 0) {
    const std::string why = reply.substr(reply.rfind("error: ", 0) == 0 ? 7 : 0);
    throw std::invalid_argument(why.substr(0, why.find_last_not_of('\n') + 1));
  }
  return std::atoi(reply.c_str() + 3);
}

int signal_service(const std::string& dir, const std::string& name, int sig, double timeout_s) {
  if (!keeper_of(dir)) throw std::runtime_error("no stack is up in " + dir + " (no live keeper.pid)");
  for (const auto& [n, pid] : stack_pids(dir)) {
    if (n != name) continue;
    if (!process_alive(pid)) throw std::invalid_argument("mrac-" + name + " (pid " + std::to_string(pid) + ") does not run");
    if (::kill(pid, sig) != 0)
      throw std::runtime_error("kill(" + std::to_string(pid) + ", " + std::to_string(sig) + "): " + std::strerror(errno));
    if (sig == SIGTERM || sig == SIGINT || sig == SIGKILL) {
      // Gone once the keeper reaped it (a zombie still answers kill(pid, 0)).
      const auto end = Clock::now() + std::chrono::milliseconds(static_cast<long>(timeout_s * 1000));
      while (process_alive(pid)) {
        if (Clock::now() > end)
          throw std::runtime_error("mrac-" + name + " (pid " + std::to_string(pid) + ") still runs " +
                                   std::to_string(timeout_s) + " s after signal " + std::to_string(sig));
        std::this_thread::sleep_for(std::chrono::milliseconds(10));
      }
    }
    return pid;
  }
  throw std::invalid_argument("'" + name + "' is not a service of the stack in " + dir + " (" +
                              stack_value(dir, "services") + ")");
}

std::vector<std::pair<std::string, int>> stack_pids(const std::string& dir) {
  std::vector<std::pair<std::string, int>> out;
  std::istringstream names(stack_value(dir, "services")), pids(read_all(dir + "/pids"));
  std::string n, p;
  while (std::getline(names, n, ',') && std::getline(pids, p)) out.emplace_back(n, std::atoi(p.c_str()));
  return out;
}

}  // namespace nanomrac::stack
