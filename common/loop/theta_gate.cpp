#include "loop/theta_gate.hpp"

#include <cmath>

namespace nanomrac::loop {

const char* to_string(ThetaVerdict v) noexcept {
  switch (v) {
    case ThetaVerdict::kAccepted: return "accepted";
    case ThetaVerdict::kOtherRun: return "belongs to another run";
    case ThetaVerdict::kForeign: return "not from the estimator bound to this run";
    case ThetaVerdict::kStale: return "sequence number not increasing";
    case ThetaVerdict::kCheckFailed: return "failed the theta_c check";
    case ThetaVerdict::kJump: return "absurd jump (c0, b0 or a0 by more than the allowed fraction at once)";
    case ThetaVerdict::kBeyondHorizon: return "valid_from beyond the schedule";
  }
  return "?";
}

ThetaGate::ThetaGate(const control::DesignSpec& spec, std::uint64_t run_id, const control::PlantParameters& p0,
                     std::uint64_t horizon, double max_jump)
    : mapper_(spec), run_id_(run_id), horizon_(horizon), max_jump_(max_jump), last_(p0) {
  control::ThetaC t;
  if (mapper_.map(p0, t) == control::MapStatus::kOk) last_c0_ = t.c0;
}

ThetaVerdict ThetaGate::admit(const ThetaProposal& p, const std::string& writer, std::uint64_t k_now,
                              ThetaUpdate& out, bool checked_here) {
  if (p.run_id != run_id_) return ThetaVerdict::kOtherRun;
  if (!bound_.empty() && writer != bound_) return ThetaVerdict::kForeign;
  if (p.seq <= last_seq_) return ThetaVerdict::kStale;
  last_check_ = checked_here ? control::ThetaCheck::kOk : mapper_.check(p.estimate, p.theta, kCheckTolerance);
  if (last_check_ != control::ThetaCheck::kOk) return ThetaVerdict::kCheckFailed;
  auto jumped = [this](double now, double before) {
    return before != 0.0 && !(std::abs(now / before - 1.0) <= max_jump_);
  };
  if (jumped(p.theta.c0, last_c0_) || jumped(p.estimate.b0, last_.b0) || jumped(p.estimate.a0, last_.a0))
    return ThetaVerdict::kJump;
  if (p.valid_from > k_now + horizon_) return ThetaVerdict::kBeyondHorizon;
  bound_ = writer;
  last_seq_ = p.seq;
  last_c0_ = p.theta.c0;
  last_ = p.estimate;
  out.seq = p.seq;
  out.valid_from = p.valid_from;
  out.publish_ns = p.publish_ns;
  out.theta = control::to_scaled(p.theta, mapper_.omega_n());
  return ThetaVerdict::kAccepted;
}

}  // namespace nanomrac::loop
