#pragma once
// The one reader of nanomrac's YAML files and texts (service configurations, `mrac sim`,
// `mrac design`, the gateway's ValidateConfig/ApplyConfig): exactly one document, a mapping
// at the top, keys that are plain scalars. Ambiguous input is refused, never guessed: a
// second document (yaml-cpp would keep the first silently), a mapping or a sequence used as
// a key, a key given twice (yaml_keys.hpp), a directory given as the file. Every refusal is a
// std::invalid_argument that names the file (or `where`) and the problem: exit 2 in the
// programs, INVALID_ARGUMENT through the gateway.
#include <string>

#include <yaml-cpp/yaml.h>

namespace nanomrac::config {

/// The file's one document (Null for an empty file).
YAML::Node load_yaml_file(const std::string& path);
/// The text's one document; `where` names it in errors.
YAML::Node parse_yaml(const std::string& text, const std::string& where);

}  // namespace nanomrac::config
