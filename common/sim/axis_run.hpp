#pragma once
// One axis of an offline run, one sample at a time: the loop's run core (loop/run_core.hpp)
// over the axis's DAQ channel, the estimator service's RunEstimator on the sample, and its
// theta_c through the loop's gate into the core — the per-sample rules of sim::run (one axis)
// and sim::scan (each axis of a stage), written once.
//   step = core.tick(daq, k, s);  [fatal: stop]  est.sample(k, u_k, y_k);
//   at a slot: theta_c (valid_from = k + D) -> gate -> core.offer
// Configure time allocates; step() does not.
#include <cstdint>
#include <stdexcept>
#include <string>

#include "estimation/run_estimator.hpp"
#include "loop/run_core.hpp"
#include "loop/theta_gate.hpp"
#include "sim/experiment.hpp"

namespace nanomrac::sim {

class AxisRun {
 public:
  /// cfg: the axis's run (estimator, theta schedule, guard, gate); core: its core's
  /// configuration (core_config(cfg), with a trajectory axis for a scan); run_id: the gate's.
  AxisRun(const SimConfig& cfg, const loop::CoreConfig& core_cfg, std::uint64_t run_id)
      : theta0_(loop::initial_estimate(cfg.experiment)),
        map_every_(static_cast<std::uint64_t>(cfg.estimator.map_every)),
        delay_(static_cast<std::uint64_t>(cfg.theta_delay)),
        run_id_(run_id),
        est(estimator_config(cfg), theta0_, cfg.experiment.adapt, map_every_, delay_),
        core(core_cfg, theta0_, cfg.guard, cfg.estimator.spec.fs, /*timed=*/false),
        gate(cfg.estimator.spec, run_id, theta0_, delay_ + map_every_ + 1, cfg.max_theta_jump),
        est_checks_as_gate_(cfg.estimator.check_tolerance <= loop::ThetaGate::kCheckTolerance) {}

  struct Out {
    loop::RunCore::Step step = loop::RunCore::Step::kOk;
    estimation::RunEstimator::Step st{};
    bool sampled = false;  // the estimator had the sample (not after a fatal step)
  };

  /// Sample k on `daq` (a loop::Daq or a final backend), `s` the loop's sample.
  template <class D>
  Out step(D& daq, std::uint64_t k, loop::LoopSample& s) {
    Out o;
    o.step = core.tick(daq, k, s);
    if (o.step != loop::RunCore::Step::kOk && o.step != loop::RunCore::Step::kGuard) return o;
    o.st = est.sample(k, s.u, s.y);
    o.sampled = true;
    if (o.st.publish) {
      // theta_c mapped at sample k applies from k + D, as valid_from in the services. The
      // estimator's own check at this slot is the gate's.
      const bool checked_here = o.st.mapped && est_checks_as_gate_;
      const loop::ThetaProposal p{run_id_, est.sequence(k), est.valid_from(k), 0, est.estimator().theta_c(), o.st.p};
      loop::ThetaUpdate u;
      if (const loop::ThetaVerdict v = gate.admit(p, kWriter, k + 1, u, checked_here); v != loop::ThetaVerdict::kAccepted) {
        ++gate_refusals;
        gate_refusal = loop::to_string(v);
      } else if (!core.offer(u)) {
        throw std::logic_error("theta_c queue full (validate() bounds theta_delay / map_every)");
      }
    }
    return o;
  }

 private:
  inline static const std::string kWriter = "sim";
  control::PlantParameters theta0_;
  std::uint64_t map_every_, delay_, run_id_;

 public:
  estimation::RunEstimator est;
  loop::RunCore core;
  loop::ThetaGate gate;
  std::uint64_t gate_refusals = 0;
  std::string gate_refusal;

 private:
  bool est_checks_as_gate_;
};

}  // namespace nanomrac::sim
