#pragma once
// Command-line checks shared by the mrac CLI and the services, before CLI11 parses: an
// empty value ("--fc ''") is refused by name (CLI11 would read it as 0 and the range
// check would then blame a 0 nobody typed). Returns the error message, "" when fine.
#include <string>

namespace nanomrac::config {

inline std::string empty_value_message(int argc, char** argv) {
  for (int i = 1; i < argc; ++i) {
    const std::string a = argv[i];
    if (!a.empty()) continue;
    const std::string opt = i > 1 ? argv[i - 1] : "";
    return (opt.rfind("--", 0) == 0 ? opt : std::string("an argument")) + ": empty value";
  }
  return {};
}

}  // namespace nanomrac::config
