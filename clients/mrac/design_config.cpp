#include "design_config.hpp"

#include <cerrno>
#include <cstdlib>
#include <fstream>
#include <limits>
#include <set>

#include <nlohmann/json.hpp>

#include <yaml-cpp/yaml.h>

#include "config/yaml_file.hpp"
#include "config/yaml_keys.hpp"

namespace nanomrac::cli {

namespace {

void check_keys(const YAML::Node& node, const std::string& where, const std::set<std::string>& allowed) {
  if (const std::string m = config::unknown_key_message(node, where, allowed); !m.empty()) throw InputError(m);
}

template <typename T>
void read(const YAML::Node& node, const std::string& where, const char* key, T& out) {
  if (!node[key]) return;
  try {
    out = node[key].as<T>();
  } catch (const YAML::Exception&) {
    std::string v = YAML::Dump(node[key]);
    if (v.size() > 40) v = v.substr(0, 40) + "...";
    throw InputError(where + "." + key + " = '" + v + "': expected a " +
                     (std::is_same_v<T, bool> ? "boolean" : "number"));
  }
}

}  // namespace

void load_design_yaml(const std::string& path, DesignInputs& in) {
  YAML::Node root;
  try {
    root = config::load_yaml_file(path);  // the services' reader: one document, plain keys
  } catch (const std::invalid_argument& e) {
    throw InputError(std::string("--config ") + e.what());
  }
  if (root.IsNull()) return;
  check_keys(root, path, {"plant", "design", "uncertainty"});
  if (const auto p = root["plant"]) {
    check_keys(p, "plant", {"b0", "a1", "a0"});
    read(p, "plant", "b0", in.plant.b0);
    read(p, "plant", "a1", in.plant.a1);
    read(p, "plant", "a0", in.plant.a0);
  }
  if (const auto d = root["design"]) {
    check_keys(d, "design", {"fc", "fm", "fl", "fs"});
    read(d, "design", "fc", in.fc_hz);
    read(d, "design", "fm", in.fm_hz);
    read(d, "design", "fl", in.fl_hz);
    read(d, "design", "fs", in.fs_hz);
  }
  if (const auto u = root["uncertainty"]) {
    check_keys(u, "uncertainty", {"gain_increase", "gain_decrease", "payload_change"});
    read(u, "uncertainty", "gain_increase", in.gain_increase);
    read(u, "uncertainty", "gain_decrease", in.gain_decrease);
    read(u, "uncertainty", "payload_change", in.payload_change);
  }
}

void load_ident_result(const std::string& path, DesignInputs& in) {
  const bool json_file = path.size() >= 5 && path.compare(path.size() - 5, 5, ".json") == 0;
  if (!json_file) {
    load_design_yaml(path, in);  // plant.yaml is mrac design's own layout
    return;
  }
  std::ifstream f(path);
  if (!f) throw InputError("--from " + path + ": cannot open the file");
  nlohmann::json j;
  try {
    j = nlohmann::json::parse(f);
  } catch (const nlohmann::json::exception& e) {
    throw InputError("--from " + path + ": not JSON (" + std::string(e.what()) + ")");
  }
  // mrac ident's (the fit under "fit") or mrac lab ident's (the gateway's Identification: at the top).
  const nlohmann::json fit = j.is_object() && j.contains("fit") ? j["fit"] : j;
  auto value = [&](const char* key) {
    if (!fit.is_object() || !fit.contains(key) || !fit[key].is_object() || !fit[key].contains("value") || !fit[key]["value"].is_number())
      throw InputError("--from " + path + ": no " + key + ".value (not a result of mrac ident --out or mrac lab ident --out)");
    return fit[key]["value"].get<double>();
  };
  in.plant.b0 = value("b0");
  in.plant.a1 = value("a1");
  in.plant.a0 = value("a0");
  if (fit.contains("fc_used_hz") && fit["fc_used_hz"].is_number()) in.fc_hz = fit["fc_used_hz"].get<double>();
}

std::uint64_t parse_u64(const std::string& flag, const std::string& s) {
  const std::string range = " is not an integer in [0, " + std::to_string(std::numeric_limits<std::uint64_t>::max()) + "]";
  if (s.empty() || s.size() > 20 || s.find_first_not_of("0123456789") != std::string::npos)
    throw InputError(flag + " = '" + s.substr(0, 40) + "'" + range);
  errno = 0;
  const unsigned long long v = std::strtoull(s.c_str(), nullptr, 10);
  if (errno == ERANGE) throw InputError(flag + " = '" + s + "'" + range);
  return v;
}

void validate(const DesignInputs& in) {
  try {
    design::validate(in);
  } catch (const std::invalid_argument& e) {
    throw InputError(e.what());
  }
}

}  // namespace nanomrac::cli
