#include "health_command.hpp"

#include <chrono>
#include <cmath>
#include <ostream>

#include "health/health_file.hpp"

namespace nanomrac::cli {

void add_health_command(CLI::App& app, HealthCommand& c) {
  c.sub = app.add_subcommand("health", "is a service healthy? (its --health-file; for container healthchecks)");
  c.sub->add_option("file", c.file, "the service's health file")->required();
  c.sub->add_option("--max-age", c.max_age_s, "s: older than this is stale (default 5)");
}

int run_health(HealthCommand& c, std::ostream& out, std::ostream& err) {
  if (!std::isfinite(c.max_age_s) || c.max_age_s <= 0 || c.max_age_s > 3600) {
    err << "mrac health: --max-age " << c.max_age_s << " is out of range (0, 3600] s\n";
    return 2;
  }
  const auto v = health::check(c.file, std::chrono::milliseconds(static_cast<long long>(c.max_age_s * 1000.0)),
                               health::unix_ms_now());
  (v.healthy ? out : err) << (v.healthy ? "healthy: " : "unhealthy: ") << v.message << "\n";
  return v.healthy ? 0 : 1;
}

}  // namespace nanomrac::cli
