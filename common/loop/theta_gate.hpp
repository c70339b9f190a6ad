#pragma once
// The one gate every theta_c from another process passes before it may reach the law
// (the loop service's theta_c thread; non-RT):
//  - it belongs to the run in force (a theta_c of an earlier run is ignored: not counted
//    as a refusal);
//  - it comes from the estimator bound to the run: the first writer whose theta_c is
//    accepted; another writer's (a second estimator, a stranger) is refused as foreign
//    until the bound one is declared lost (unbind());
//  - its sequence number increases (a replayed or reordered one is ignored);
//  - SylvesterMapper::check: finite, kp > 0, solves eq. (7) for its estimate, nominal
//    loop stable;
//  - no absurd jump: c0, or the b0 or a0 it was mapped from (a1 is too poorly identified
//    to judge), changing by more than max_jump (relative, loop.max_theta_jump) at once;
//  - valid_from not beyond k + horizon (it would hold every later theta_c behind it).
// Accepted: the update for ClosedLoop::offer(), in the law's scaled form.

#include <cstdint>
#include <string>

#include "control/mrc_design.hpp"
#include "loop/closed_loop.hpp"

namespace nanomrac::loop {

enum class ThetaVerdict { kAccepted, kOtherRun, kForeign, kStale, kCheckFailed, kJump, kBeyondHorizon };
const char* to_string(ThetaVerdict v) noexcept;

/// A theta_c as it arrives (message already converted).
struct ThetaProposal {
  std::uint64_t run_id = 0, seq = 0, valid_from = 0;
  std::int64_t publish_ns = 0;
  control::ThetaC theta;
  control::PlantParameters estimate;  // the theta_hat it was mapped from
};

class ThetaGate {
 public:
  /// theta0 / p0: the run's initial theta_c and estimate (the reference for the jump
  /// check); horizon: samples beyond the current k that valid_from may lie.
  ThetaGate(const control::DesignSpec& spec, std::uint64_t run_id, const control::PlantParameters& p0,
            std::uint64_t horizon, double max_jump = 0.5);

  /// writer: who sent it (dds::writer_id); k_now: the loop's current sample. On
  /// kAccepted fills `out`; check_detail says why a kCheckFailed was refused.
  /// checked_here: the theta_c was mapped from p.estimate and passed SylvesterMapper::check
  /// with this spec and a tolerance no looser than the gate's, in this process (an offline
  /// run's own estimator at this slot): that check is not repeated (its verdict is kOk by
  /// construction); every other rule is applied.
  ThetaVerdict admit(const ThetaProposal& p, const std::string& writer, std::uint64_t k_now, ThetaUpdate& out,
                     bool checked_here = false);
  /// The relative Bezout residual the gate's check accepts.
  static constexpr double kCheckTolerance = 1e-6;
  /// The bound estimator was lost: the next accepted theta_c binds its writer (a
  /// restarted estimator). Its sequence and jump references stay.
  void unbind() { bound_.clear(); }
  [[nodiscard]] const std::string& bound() const noexcept { return bound_; }
  [[nodiscard]] control::ThetaCheck check_detail() const noexcept { return last_check_; }

 private:
  control::SylvesterMapper mapper_;
  std::uint64_t run_id_, horizon_;
  double max_jump_;
  std::uint64_t last_seq_ = 0;
  double last_c0_ = 0.0;
  control::PlantParameters last_;
  control::ThetaCheck last_check_ = control::ThetaCheck::kOk;
  std::string bound_;
};

}  // namespace nanomrac::loop
