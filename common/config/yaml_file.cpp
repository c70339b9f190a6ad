#include "config/yaml_file.hpp"

#include <filesystem>
#include <fstream>
#include <sstream>
#include <stdexcept>
#include <vector>

namespace nanomrac::config {

namespace {

// Every key of every mapping below `n` a scalar (`where` names the path for the error).
void check_scalar_keys(const YAML::Node& n, const std::string& where) {
  if (n.IsMap()) {
    for (const auto& kv : n) {
      if (!kv.first.IsScalar())
        throw std::invalid_argument(where + ": a " + (kv.first.IsMap() ? "mapping" : "sequence") +
                                    " used as a key (keys are plain names)");
      check_scalar_keys(kv.second, where + "." + kv.first.Scalar());
    }
  } else if (n.IsSequence()) {
    for (std::size_t i = 0; i < n.size(); ++i) check_scalar_keys(n[i], where + "[" + std::to_string(i) + "]");
  }
}

YAML::Node one_document(const std::string& text, const std::string& where) {
  std::vector<YAML::Node> docs;
  try {
    docs = YAML::LoadAll(text);
  } catch (const YAML::Exception& e) {
    throw std::invalid_argument(where + ": invalid YAML: " + e.what());
  }
  if (docs.size() > 1)
    throw std::invalid_argument(where + ": " + std::to_string(docs.size()) +
                                " YAML documents ('---'): one configuration per file");
  if (docs.empty()) return YAML::Node();
  check_scalar_keys(docs.front(), where);
  return docs.front();
}

}  // namespace

YAML::Node load_yaml_file(const std::string& path) {
  std::error_code ec;
  if (std::filesystem::is_directory(path, ec)) throw std::invalid_argument(path + ": is a directory, not a YAML file");
  std::ifstream f(path, std::ios::binary);
  if (!f) throw std::invalid_argument(path + ": cannot read the file");
  std::ostringstream s;
  s << f.rdbuf();
  if (f.bad()) throw std::invalid_argument(path + ": cannot read the file");
  return one_document(s.str(), path);
}

YAML::Node parse_yaml(const std::string& text, const std::string& where) { return one_document(text, where); }

}  // namespace nanomrac::config
