#pragma once
// mrac health FILE [--max-age S]: judges a service's health file (--health-file of
// mrac-loop, -estimator, -plant, -recorder; common/health/health_file.hpp) for container
// healthchecks. Exit 0: fresh and not in fault; 1: missing, stale, fault or finalized (the
// line printed says which); 2: bad input.
#include <iosfwd>
#include <string>

#include <CLI/CLI.hpp>

namespace nanomrac::cli {

struct HealthCommand {
  CLI::App* sub = nullptr;
  std::string file;
  double max_age_s = 5.0;
};
void add_health_command(CLI::App& app, HealthCommand& c);
int run_health(HealthCommand& c, std::ostream& out, std::ostream& err);

}  // namespace nanomrac::cli
