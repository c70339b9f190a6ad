// LabService: configuration and design (ValidateConfig, ApplyConfig, GetConfig, AnalyzeDesign,
// SearchDesignGrid).
#include "lab_service.hpp"


#include <algorithm>
#include <cerrno>
#include <cmath>
#include <cstring>
#include <thread>

#include <spdlog/spdlog.h>
#include <yaml-cpp/yaml.h>

#include "config/yaml_file.hpp"
#include "control/grid_search.hpp"
#include "dds/convert.hpp"
#include "lab/convert.hpp"
#include "lab_service_internal.hpp"

namespace nanomrac::gateway {

using grpc::Status;
using grpc::StatusCode;
using Clock = std::chrono::steady_clock;
using namespace internal;  // NOLINT: the gateway's own helpers

// ---------------------------------------------------------------- configuration

Status LabService::config_from(const v1::ConfigSource& src, const std::string& field, config::ServiceConfig& cfg,
                               std::optional<loop::RunSpec>& experiment) const {
  try {
    if (src.has_config()) {
      cfg = lab::from_proto(src.config(), field + ".config");
      return Status::OK;
    }
    if (src.source_case() == v1::ConfigSource::kYaml) {
      const std::string& text = src.yaml();
      if (text.size() > limits_.max_yaml_bytes)
        return invalid(field + ".yaml: " + std::to_string(text.size()) + " bytes is more than the limit of " +
                       std::to_string(limits_.max_yaml_bytes));
      cfg = config::parse_service_config(text, field + ".yaml");
      const YAML::Node root = config::parse_yaml(text, field + ".yaml");  // parsed fine just above
      if (root.IsMap() && root["dds"])
        return invalid(field + ".yaml: the dds section cannot be set through the gateway (it is each process's own)");
      if (root.IsMap() && root["loop"] && root["loop"]["rt"])
        return invalid(field + ".yaml: loop.rt cannot be set through the gateway (it is the loop process's own)");
      try {
        config::validate(cfg);
      } catch (const std::invalid_argument& e) {
        return invalid(field + ".yaml: " + e.what());
      }
      if (root.IsMap() && root["experiment"]) {
        try {
          config::validate_run(cfg, cfg.run);
        } catch (const std::invalid_argument& e) {
          return invalid(field + ".yaml: " + e.what());
        }
        experiment = cfg.run;
      }
      return Status::OK;
    }
    return invalid(field + ": neither config nor yaml is given");
  } catch (const std::invalid_argument& e) {
    return invalid(e.what());
  } catch (const YAML::Exception& e) {
    return invalid(field + ".yaml: invalid YAML: " + e.what());
  }
}

Status LabService::GetConfig(grpc::ServerContext* ctx, const v1::GetConfigRequest*, v1::Configuration* resp) {
  Caller c;
  if (Status st = authenticate(ctx, Role::kViewer, c); !st.ok()) return st;
  const StageSnapshot snap = link_.snapshot();
  if (!snap.loop_reachable) return unavailable("mrac-loop is not reachable: the configuration in force is unknown");
  const auto cfg = in_force(snap);
  if (!cfg) return precondition("the loop is unconfigured: apply a configuration first (ApplyConfig)");
  *resp = lab::to_proto(*cfg, snap.config->config_id());
  return Status::OK;
}

namespace {
// The design of a configuration's tuning for the stage of Table I case 1 (what `mrac
// design --fc .. --fm .. --fl .. --fs ..` analyses).
Status design_of(const config::ServiceConfig& cfg, v1::DesignReport* out) {
  design::DesignQuery q;
  const auto& s = cfg.estimator.spec;
  q.fc_hz = s.omega_c / (2 * M_PI);
  q.fm_hz = s.omega_m / (2 * M_PI);
  q.fl_hz = s.omega_l / (2 * M_PI);
  q.fs_hz = s.fs;
  try {
    design::validate(q);
    const auto a = design::analyse(q);
    *out = lab::to_proto(q, a);
    if (!a.report.stable) return invalid("design: the nominal loop of this tuning is unstable (closed-loop poles in Re >= 0)");
  } catch (const std::invalid_argument& e) {
    return invalid(std::string("design: ") + e.what());
  }
  return Status::OK;
}
}  // namespace

Status LabService::ValidateConfig(grpc::ServerContext* ctx, const v1::ValidateConfigRequest* req,
                                  v1::ValidateConfigResponse* resp) {
  Caller c;
  if (Status st = authenticate(ctx, Role::kViewer, c); !st.ok()) return st;
  if (Status st = check_request(*req); !st.ok()) return st;
  config::ServiceConfig cfg;
  std::optional<loop::RunSpec> experiment;
  if (Status st = config_from(req->source(), "source", cfg, experiment); !st.ok()) return st;
  if (Status st = design_of(cfg, resp->mutable_design()); !st.ok()) return st;
  *resp->mutable_effective() = lab::to_proto(cfg);
  if (experiment) *resp->mutable_experiment() = lab::to_proto(*experiment);
  return Status::OK;
}

Status LabService::ApplyConfig(grpc::ServerContext* ctx, const v1::ApplyConfigRequest* req,
                               v1::ApplyConfigResponse* resp) {
  return mutate(ctx, "ApplyConfig", Role::kAdmin, true, req->request_id(), resp, [&](const Caller&, Outcome& o) {
    if (Status st = check_request(*req); !st.ok()) return st;
    config::ServiceConfig cfg;
    std::optional<loop::RunSpec> experiment;
    if (Status st = config_from(req->source(), "source", cfg, experiment); !st.ok()) return st;
    if (Status st = design_of(cfg, resp->mutable_design()); !st.ok()) return st;
    msg::Command cmd = link_.make(msg::CMD_CONFIGURE);
    cmd.config(dds::to_msg(cfg));
    Status st = command(ctx, cmd, false, resp->mutable_result(), o);
    // An admin's call (this method's role): what it leaves unsafe is in the audit entry.
    std::string unsafe;
    for (const auto& u : config::unsafe_settings(cfg)) unsafe += (unsafe.empty() ? "" : "; ") + u;
    if (!unsafe.empty()) o.detail = "UNSAFE: " + unsafe + (o.detail.empty() ? "" : " | " + o.detail);
    resp->mutable_result()->set_request_id(req->request_id());
    if (st.ok()) {
      *resp->mutable_applied() = lab::to_proto(cfg, resp->result().config_id());
      // A run started right after this call is checked against this configuration, not the
      // one before it (the loop's message of it may still be on its way: a realtime start
      // was once refused for the previous configuration's DAQ).
      if (resp->result().accepted()) link_.note_configured(dds::to_msg(cfg, resp->result().config_id()));
    }
    return st;
  });
}

// ---------------------------------------------------------------- design

Status LabService::AnalyzeDesign(grpc::ServerContext* ctx, const v1::AnalyzeDesignRequest* req, v1::DesignReport* resp) {
  Caller c;
  if (Status st = authenticate(ctx, Role::kViewer, c); !st.ok()) return st;
  if (Status st = check_request(*req); !st.ok()) return st;
  design::DesignQuery q;
  if (req->has_plant()) q.plant = {req->plant().b0(), req->plant().a1(), req->plant().a0()};
  const auto& d = req->design();
  if (d.has_fc()) q.fc_hz = d.fc();
  if (d.has_fm()) q.fm_hz = d.fm();
  if (d.has_fl()) q.fl_hz = d.fl();
  if (d.has_fs()) q.fs_hz = d.fs();
  if (req->has_gain_increase()) q.gain_increase = req->gain_increase();
  if (req->has_gain_decrease()) q.gain_decrease = req->gain_decrease();
  q.payload_change = req->payload_uncertainty();
  if (req->bode_points() > 10000)
    return invalid("bode_points = " + std::to_string(req->bode_points()) + " is out of range [0, 10000]");
  const double lo = req->has_bode_min_hz() ? req->bode_min_hz() : 0.1;
  const double hi = req->has_bode_max_hz() ? req->bode_max_hz() : q.fs_hz / 2.0;
  if (req->bode_points() > 0 && !(lo > 0.0 && lo < hi && hi <= 1e7))
    return invalid("bode_min_hz, bode_max_hz = " + std::to_string(lo) + ", " + std::to_string(hi) +
                   ": need 0 < min < max <= 1e7 Hz");
  try {
    design::validate(q);
  } catch (const std::invalid_argument& e) {
    return invalid(e.what());
  }
  auto done = heavy_.submit([&] {
    const auto a = design::analyse(q);
    *resp = lab::to_proto(q, a, static_cast<int>(req->bode_points()), lo, hi);
  });
  if (!done) return busy();
  try {
    done->get();
  } catch (const std::invalid_argument& e) {
    return invalid(e.what());
  }
  return Status::OK;
}

Status LabService::busy() const {
  return {StatusCode::RESOURCE_EXHAUSTED,
          "design queries: " + std::to_string(heavy_.workers()) + " running and " +
              std::to_string(heavy_.max_waiting()) +
              " waiting already (the most admitted: they run below the loop's priority); retry later"};
}

namespace {
struct Cancelled {};
}  // namespace

Status LabService::SearchDesignGrid(grpc::ServerContext* ctx, const v1::SearchDesignGridRequest* req,
                                    v1::SearchDesignGridResponse* resp) {
  Caller c;
  if (Status st = authenticate(ctx, Role::kViewer, c); !st.ok()) return st;
  if (Status st = check_request(*req); !st.ok()) return st;
  control::GridSpec g;
  if (req->has_fs()) g.fs = req->fs();
  auto axis = [](const v1::GridAxis& a) { return control::GridAxis{a.lo_hz(), a.hi_hz(), a.step_hz()}; };
  if (req->has_fm()) g.fm = axis(req->fm());
  if (req->has_fc()) g.fc = axis(req->fc());
  if (req->has_fl()) {
    g.fl = axis(req->fl());
    g.tie_fm_fl = false;
  }
  if (req->has_gain_increase()) g.uncertainty.gain_increase = req->gain_increase();
  if (req->has_gain_decrease()) g.uncertainty.gain_decrease = req->gain_decrease();
  try {
    control::validate(g);
  } catch (const std::invalid_argument& e) {
    return invalid(e.what());
  }
  const std::size_t n = g.fm.values().size() * g.fc.values().size() * (g.tie_fm_fl ? 1 : g.fl.values().size());
  if (n > 20000)
    return invalid("the grid has " + std::to_string(n) + " triples; at most 20000 per call (use coarser steps)");
  control::GridResult r;
  // On the heavy-work thread (lowest CPU priority, bounded queue), never on this one.
  auto done = heavy_.submit([&] {
    r = control::grid_search(g, [&](std::size_t, std::size_t) {
      if (ctx->IsCancelled() || stopping_.load()) throw Cancelled{};
    });
  });
  if (!done) return busy();
  try {
    done->get();
  } catch (const Cancelled&) {
    return {StatusCode::CANCELLED, "cancelled or past its deadline"};
  }
  resp->set_evaluated(r.evaluated);
  resp->set_feasible(r.feasible);
  resp->set_tied_fm_fl(g.tie_fm_fl);
  resp->set_criterion(std::string("feasible: eq. (10) and stability for both Table I cases; per (fm, fl") +
                      (g.tie_fm_fl ? " = fm" : "") +
                      ") the fc of lowest worst-case ||S||inf; choice: highest worst-case S bandwidth");
  auto put = [](const control::GridCandidate& c, v1::GridCandidate* o) {
    o->set_fm_hz(c.fm_hz);
    o->set_fl_hz(c.fl_hz);
    o->set_fc_hz(c.fc_hz);
    o->set_margin(c.margin);
    o->set_s_peak(c.s_peak);
    o->set_s_bandwidth_hz(c.s_bandwidth_hz);
  };
  for (const auto& p : r.per_pair) put(p, resp->add_feasible_per_pair());
  if (r.best) put(*r.best, resp->mutable_choice());
  return Status::OK;
}

}  // namespace nanomrac::gateway
