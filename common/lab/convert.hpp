#pragma once
// The lab API's messages (nanomrac.lab.v1) <-> the domain objects. Lossless for numbers
// (doubles copied). Unset optional fields keep the defaults of the object they are read
// into (the paper's values), as a missing key of a YAML configuration does. Errors are
// std::invalid_argument naming the field by its path in the request
// ("config.estimator.gamma: 2 values given, 3 expected").

#include <string>

#include <google/protobuf/message.h>

#include "config/service_config.hpp"
#include "design/design_report.hpp"
#include "loop/run_spec.hpp"
#include "nanomrac/lab/v1/lab.pb.h"

namespace nanomrac::lab {

namespace v1 = ::nanomrac::lab::v1;

/// Every double finite and every enum a known value, in the whole message; `path` names
/// the message ("config"). Throws std::invalid_argument naming the first bad field.
void check_fields(const google::protobuf::Message& m, const std::string& path);

/// The message over the defaults (`base`: its dds and rt parts and run are kept), then
/// config::validate; errors name "<path>.<section>.<key>".
config::ServiceConfig from_proto(const v1::Configuration& m, const std::string& path = "config",
                                 const config::ServiceConfig& base = {});
/// Every field set.
v1::Configuration to_proto(const config::ServiceConfig& c, std::uint64_t config_id = 0);

/// A preset (default payload-step), then the fields given; then loop::validate (unlimited
/// duration allowed). Errors name "<path>.<field>".
loop::RunSpec from_proto(const v1::RunSpec& m, const std::string& path = "spec");
/// Every field set (preset = the spec's name).
v1::RunSpec to_proto(const loop::RunSpec& s);

config::LoopSettings::Clock from_proto(v1::ClockMode c);
v1::ClockMode to_proto(config::LoopSettings::Clock c);

/// A design report of `mrac design --json`'s numbers (and bode points when asked).
v1::DesignReport to_proto(const design::DesignQuery& q, const design::DesignAnalysis& a, int bode_points = 0,
                          double bode_min_hz = 0.1, double bode_max_hz = 0.0);

/// runs/{id} or a bare id -> id; "runs/latest", "runs/current" (the active run, else the last)
/// and "" -> 0. Throws naming `field` and the forms it takes.
std::uint64_t parse_run_name(const std::string& name, const std::string& field);
/// "runs/latest" or its older name "runs/current": the active run, else the last.
bool names_latest_run(const std::string& name);
std::string run_name(std::uint64_t run_id);

/// 32 random hex digits (/dev/urandom): request ids, lease ids.
std::string random_hex_id();
/// The name of a gRPC status code (OK, INVALID_ARGUMENT, ...), for logs, the audit and
/// the CLI (the value of grpc::StatusCode).
const char* status_code_name(int code) noexcept;

}  // namespace nanomrac::lab
