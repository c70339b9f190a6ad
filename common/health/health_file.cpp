#include "health/health_file.hpp"

#include <unistd.h>

#include <cstdio>
#include <fstream>
#include <sstream>
#include <system_error>

#include <fmt/format.h>

namespace nanomrac::health {

namespace {
constexpr const char* kMagic = "nanomrac-health";
std::string one_line(std::string s) {
  for (char& c : s)
    if (c == '\n' || c == '\r') c = ' ';
  return s;
}
}  // namespace

std::string format(const Entry& e) {
  return fmt::format("{} 1 {} {} {} {} {}", kMagic, e.service, e.state, e.unix_ms, e.pid, one_line(e.reason));
}

std::optional<Entry> parse(const std::string& line, std::string* why) {
  std::istringstream in(line);
  std::string magic;
  int version = 0;
  Entry e;
  if (!(in >> magic >> version) || magic != kMagic) {
    if (why) *why = "not a nanomrac health line (it starts '" + line.substr(0, 32) + "')";
    return std::nullopt;
  }
  if (version != 1) {
    if (why) *why = "health line version " + std::to_string(version) + " (this mrac reads 1)";
    return std::nullopt;
  }
  if (!(in >> e.service >> e.state >> e.unix_ms >> e.pid)) {
    if (why) *why = "truncated health line '" + line.substr(0, 80) + "'";
    return std::nullopt;
  }
  std::getline(in >> std::ws, e.reason);
  return e;
}

std::int64_t unix_ms_now() {
  return std::chrono::duration_cast<std::chrono::milliseconds>(std::chrono::system_clock::now().time_since_epoch())
      .count();
}

Writer::Writer(std::string path, std::string service) : path_(std::move(path)), service_(std::move(service)) {}

void Writer::update(const std::string& state, const std::string& reason, std::chrono::milliseconds every) {
  if (path_.empty()) return;
  const auto now = std::chrono::steady_clock::now();
  if (state == state_ && reason == reason_ && now < next_) return;
  state_ = state;
  reason_ = reason;
  next_ = now + every;
  const std::string tmp = path_ + ".tmp";
  bool ok = false;
  if (std::FILE* f = std::fopen(tmp.c_str(), "w")) {
    const std::string line = format({service_, state, reason, unix_ms_now(), static_cast<long>(::getpid())}) + "\n";
    ok = std::fwrite(line.data(), 1, line.size(), f) == line.size();
    ok = (std::fclose(f) == 0) && ok;
    ok = ok && std::rename(tmp.c_str(), path_.c_str()) == 0;
  }
  if (!ok && !warned_) {  // once: the service goes on, its healthcheck will say unhealthy
    warned_ = true;
    std::fprintf(stderr, "%s: cannot write the health file %s: %s\n", service_.c_str(), path_.c_str(),
                 std::error_code(errno, std::generic_category()).message().c_str());
  }
}

void Writer::remove() {
  if (!path_.empty()) std::remove(path_.c_str());
}

Verdict check(const std::string& path, std::chrono::milliseconds max_age, std::int64_t now_ms) {
  std::ifstream in(path);
  if (!in) return {false, "no health file " + path + " (the service is not running, or runs without --health-file)"};
  std::string line, why;
  std::getline(in, line);
  const auto e = parse(line, &why);
  if (!e) return {false, path + ": " + why};
  const double age_s = static_cast<double>(now_ms - e->unix_ms) / 1000.0;
  const std::string what = fmt::format("{} {} ({}), pid {}, written {:.1f} s ago", e->service, e->state,
                                       e->reason, e->pid, age_s);
  if (now_ms - e->unix_ms > max_age.count())
    return {false, fmt::format("{}: stale, older than {:.1f} s: the service's main thread is stuck or gone", what,
                               static_cast<double>(max_age.count()) / 1000.0)};
  if (e->state == "fault" || e->state == "finalized") return {false, what};
  return {true, what};
}

}  // namespace nanomrac::health
