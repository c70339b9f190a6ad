#pragma once
// What the LabService's files (lab_service*.cpp) share: status helpers, request checks, the
// DDS -> proto enum and summary mappings, the caller's remaining deadline. Internal to the
// gateway.
#include <algorithm>
#include <chrono>
#include <optional>
#include <string>

#include "dds/convert.hpp"
#include "lab/convert.hpp"
#include "lab_service.hpp"

namespace nanomrac::gateway::internal {

using grpc::Status;
using grpc::StatusCode;

inline constexpr std::size_t kMaxRequestId = 128;
inline constexpr int kBatchSamples = 1000;                  // samples per SampleBatch (at least)
inline constexpr std::chrono::milliseconds kBatchAge{10};   // or what came within this time

inline Status invalid(const std::string& m) { return {StatusCode::INVALID_ARGUMENT, m}; }
inline Status precondition(const std::string& m) { return {StatusCode::FAILED_PRECONDITION, m}; }
inline Status unavailable(const std::string& m) { return {StatusCode::UNAVAILABLE, m}; }

// A run-book error as a status.
inline Status book_status(const BookError& e) {
  switch (e.kind) {
    case BookError::Kind::kInvalid: return {StatusCode::INVALID_ARGUMENT, e.what()};
    case BookError::Kind::kNotFound: return {StatusCode::NOT_FOUND, e.what()};
    case BookError::Kind::kExists: return {StatusCode::ALREADY_EXISTS, e.what()};
    case BookError::Kind::kConflict: return {StatusCode::ABORTED, e.what()};
    case BookError::Kind::kFull: return {StatusCode::RESOURCE_EXHAUSTED, e.what()};
    case BookError::Kind::kStorage: return {StatusCode::INTERNAL, e.what()};
  }
  return {StatusCode::INTERNAL, e.what()};
}

// Every double finite, every enum known (lab::check_fields), as a status.
inline Status check_request(const google::protobuf::Message& m) {
  try {
    lab::check_fields(m, "");
    return Status::OK;
  } catch (const std::invalid_argument& e) {
    return invalid(e.what());
  }
}

inline const char* code_name(StatusCode c) { return lab::status_code_name(static_cast<int>(c)); }

inline v1::NodeState to_proto(msg::NodeState s) { return static_cast<v1::NodeState>(static_cast<int>(s) + 1); }
inline v1::Fault to_proto(msg::FaultCode f) { return static_cast<v1::Fault>(static_cast<int>(f) + 1); }
/// Of the periods that elapsed — `ticked` run, `missed` skipped — the fraction missed.
inline double missed_fraction(std::uint64_t ticked, std::uint64_t missed) {
  return ticked + missed == 0 ? 0.0 : static_cast<double>(missed) / static_cast<double>(ticked + missed);
}
inline v1::RunEnd to_proto(msg::RunEnd e) {
  switch (e) {
    case msg::RUN_END_UNSPECIFIED: return v1::RUN_END_UNSPECIFIED;
    case msg::RUN_END_COMPLETED: return v1::RUN_END_COMPLETED;
    case msg::RUN_END_STOPPED: return v1::RUN_END_STOPPED;
    case msg::RUN_END_FAULT: return v1::RUN_END_FAULT;
    case msg::RUN_END_ABORTED: return v1::RUN_END_ABORTED;
    case msg::RUN_END_LOST: return v1::RUN_END_LOST;
  }
  return v1::RUN_END_UNSPECIFIED;
}

// Time left before the caller's deadline, capped.
inline std::chrono::milliseconds remaining(const grpc::ServerContext* ctx, std::chrono::milliseconds cap) {
  const auto deadline = ctx->deadline();
  if (deadline == std::chrono::system_clock::time_point::max()) return cap;
  const auto left = std::chrono::duration_cast<std::chrono::milliseconds>(deadline - std::chrono::system_clock::now());
  return std::min(left, cap);
}

inline void fill_lease(const LeaseManager::View& v, v1::Lease* out) {
  out->set_held(v.held);
  out->set_holder(v.holder);
  out->set_lease_id(v.lease_id);
  out->set_expires_in_s(std::max(0.0, v.expires_in_s));
  out->set_acquired_unix_ms(v.acquired_unix_ms);
}

inline void fill_summary(const msg::RunSummary& s, const std::optional<msg::ThetaSlot>& est, v1::RunSummary* o) {
  o->set_end(to_proto(s.end()));
  o->set_reason(s.reason().to_string());
  o->set_samples(s.samples());
  o->set_window(s.window().to_string());
  o->set_rmse_um(s.rmse_um());
  o->set_rmse_rel(s.rmse_rel());
  o->set_max_err_um(s.max_err_um());
  o->set_max_err_rel(s.max_err_rel());
  o->set_theta_applied(s.theta_applied());
  o->set_theta_sequence(s.theta_sequence());
  o->set_theta_refusals(s.theta_refusals());
  o->set_estimator_losses(s.estimator_losses());
  o->set_ring_drops(s.ring_drops());
  o->set_blocks_published(s.blocks_published());
  o->set_overruns(s.overruns());
  o->set_missed_fraction(missed_fraction(s.samples(), s.overruns()));
  o->set_saturations(s.saturations());
  o->set_compute_p50_us(s.compute_p50_us());
  o->set_compute_p99_us(s.compute_p99_us());
  o->set_compute_max_us(s.compute_max_us());
  o->set_theta_latency_p50_us(s.theta_latency_p50_us());
  o->set_theta_latency_p99_us(s.theta_latency_p99_us());
  o->set_axes(s.axes() > 0 ? s.axes() : 1);
  if (s.move()) {
    o->mutable_move()->set_stage_ms(s.settle_ms());
    o->mutable_move()->set_reference_model_ms(s.settle_reference_model_ms());
    o->mutable_move()->set_reference_ms(s.settle_reference_ms());
  }
  if (est) {
    o->mutable_final_estimate()->set_b0(est->b0());
    o->mutable_final_estimate()->set_a1(est->a1());
    o->mutable_final_estimate()->set_a0(est->a0());
  }
}

// The configuration in force as domain object, for run validation.
inline std::optional<config::ServiceConfig> in_force(const StageSnapshot& s) {
  if (!s.config || s.config->config_id() == 0) return std::nullopt;
  try {
    return dds::from_msg(*s.config);
  } catch (const std::exception&) {
    return std::nullopt;
  }
}

}  // namespace nanomrac::gateway::internal

namespace nanomrac::gateway {

// A member template that every file's mutations instantiate.
template <typename Resp, typename Body>
grpc::Status LabService::mutate(grpc::ServerContext* ctx, const char* method, Role need, bool need_lease,
                                const std::string& request_id, Resp* resp, Body&& body, bool urgent) {
  using namespace internal;  // NOLINT
  using grpc::Status;
  using grpc::StatusCode;
  Caller caller;
  Outcome o;
  Status st = authenticate(ctx, need, caller, method, request_id.substr(0, kMaxRequestId));
  if (!st.ok()) return st;  // audited there
  if (request_id.size() > kMaxRequestId ||
      std::any_of(request_id.begin(), request_id.end(), [](unsigned char ch) { return ch < 0x21 || ch > 0x7e; })) {
    st = invalid("request_id: at most 128 printable ASCII characters without spaces");
    audit(caller, method, request_id.substr(0, kMaxRequestId), st, o);
    return st;
  }
  std::lock_guard exec(urgent ? urgent_mu_ : mutation_mu_);
  const std::string key = caller.who.name + '\n' + method + '\n' + request_id;
  if (!request_id.empty()) {
    std::unique_lock cache(cache_mu_);
    if (auto it = done_.find(key); it != done_.end()) {
      resp->ParseFromString(it->second.response);
      st = Status(it->second.code, it->second.message);
      cache.unlock();
      o.detail = "repeated request: the first answer again (not executed twice)";
      audit(caller, method, request_id, st, o);
      return st;
    }
  }
  if (need_lease) {
    if (const std::string why = lease_.check(caller.who.name); !why.empty()) st = precondition(why);
  }
  if (st.ok()) st = body(caller, o);
  // Answers that depend on nothing done (authentication, a missing lease, UNAVAILABLE, an
  // expired deadline) are not remembered: a retry must be able to succeed.
  const bool remember = !request_id.empty() && st.error_code() != StatusCode::UNAVAILABLE &&
                        st.error_code() != StatusCode::DEADLINE_EXCEEDED &&
                        !(need_lease && st.error_code() == StatusCode::FAILED_PRECONDITION && o.detail.empty());
  if (remember) {
    std::lock_guard cache(cache_mu_);
    done_[key] = Cached{st.error_code(), st.error_message(), resp->SerializeAsString()};
    done_order_.push_back(key);
    while (done_order_.size() > limits_.idempotency_entries) {
      done_.erase(done_order_.front());
      done_order_.pop_front();
    }
  }
  audit(caller, method, request_id, st, o);
  return st;
}

}  // namespace nanomrac::gateway
