#include "config_command.hpp"

#include <algorithm>
#include <ostream>
#include <string>

#include "config/fields.hpp"

namespace nanomrac::cli {

void add_config_command(CLI::App& app, ConfigCommand& c) {
  c.sub = app.add_subcommand("config", "the configuration's keys (the one table every loader, wire and check uses)");
  c.sub->require_subcommand(1);
  c.keys = c.sub->add_subcommand("keys", "list every key: unit, default, range, meaning");
  c.keys->add_flag("--markdown", c.markdown, "as the markdown table of docs/configuration.md");
}

int run_config(ConfigCommand& c, std::ostream& out, std::ostream&) {
  const auto& fs = config::fields();
  if (c.markdown) {
    const auto cell = [](std::string s) {  // a | inside a cell would end it
      for (std::size_t i = 0; (i = s.find('|', i)) != std::string::npos; i += 2) s.replace(i, 1, "\\|");
      return s;
    };
    out << "| key | unit | default | range | meaning |\n|---|---|---|---|---|\n";
    for (const auto& f : fs)
      out << "| `" << f.key << "` | " << f.unit << " | " << f.default_value << " | " << cell(f.range_text) << " | "
          << f.doc << (f.local ? " (this process's own: not on any wire)" : "") << " |\n";
    return 0;
  }
  std::size_t w = 0;
  for (const auto& f : fs) w = std::max(w, f.key.size());
  for (const auto& f : fs) {
    std::string unit = *f.unit ? std::string(" ") + f.unit : std::string();
    out << f.key << std::string(w + 2 - f.key.size(), ' ') << f.default_value << unit << "  " << f.range_text
        << "\n" << std::string(w + 2, ' ') << f.doc << (f.local ? " (this process's own: not on any wire)" : "") << "\n";
  }
  return 0;
}

}  // namespace nanomrac::cli
