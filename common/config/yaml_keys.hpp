#pragma once
// The one check of YAML mappings shared by every nanomrac configuration file: the
// mapping must be a mapping and hold only known keys, each once (YAML would keep one of
// two values silently: ambiguous input is refused, not guessed). Returns the error
// message ("" when the node is fine); callers throw their own error type with it.
#include <set>
#include <string>

#include <yaml-cpp/yaml.h>

namespace nanomrac::config {

inline std::string unknown_key_message(const YAML::Node& node, const std::string& where,
                                       const std::set<std::string>& allowed) {
  if (!node.IsMap()) {
    std::string keys;
    for (const auto& a : allowed) keys += (keys.empty() ? "" : ", ") + a + ": ...";
    return where + ": expected a mapping {" + keys + "}";
  }
  std::set<std::string> seen;
  for (const auto& kv : node) {
    const std::string key = kv.first.as<std::string>();
    if (!seen.insert(key).second) return where + "." + key + ": given twice (ambiguous)";
    if (allowed.count(key)) continue;
    std::string list;
    for (const auto& a : allowed) list += (list.empty() ? "" : ", ") + a;
    return where + "." + key + ": unknown key (allowed: " + list + ")";
  }
  return {};
}

}  // namespace nanomrac::config
