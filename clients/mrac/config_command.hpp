#pragma once
// mrac config keys [--markdown]: every configuration key of the field table
// (common/config/fields.def) with its unit, default, range and meaning, as the services,
// `mrac sim --config` and the gateway read them. --markdown writes the table of
// docs/configuration.md (a test keeps the two equal). Exit 0; 2: bad input.
#include <iosfwd>

#include <CLI/CLI.hpp>

namespace nanomrac::cli {

struct ConfigCommand {
  CLI::App* sub = nullptr;
  CLI::App* keys = nullptr;
  bool markdown = false;
};
void add_config_command(CLI::App& app, ConfigCommand& c);
int run_config(ConfigCommand& c, std::ostream& out, std::ostream& err);

}  // namespace nanomrac::cli
