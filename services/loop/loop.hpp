#pragma once
// mrac-loop's core: one RT thread (read ADC -> MRC law -> write DAC), a theta_c thread
// (DDS -> check -> lock-free queue) and a publisher thread (SPSC ring -> DDS sample
// blocks, status). The RT thread never allocates, locks, logs or calls DDS, except
// through the DDS DAQ in lockstep mode (paced by mrac-plant by design).
//
// theta_c: each message carries valid_from. lockstep: applied exactly at valid_from,
// waiting for it when it is due (the estimator maps on the absolute schedule
// (k + 1) % N == 0, so the loop knows when one is due); if none comes within
// estimator_timeout_ms the estimator is declared lost and the loop runs on the last good
// theta_c until one arrives again. freerun: at the first tick at or after both valid_from
// and its arrival (never waited for). realtime: at the first tick after arrival. Refused (non-finite, wrong sign, nominal loop unstable, or an absurd
// jump: c0, or the b0 or a0 it came from, changing by more than 50 % at once): counted,
// never applied.
//
// Missed periods (realtime): skipped, not caught up; counted as overruns.

#include <array>
#include <atomic>
#include <cstdint>
#include <string>

#include "config/service_config.hpp"
#include "control/mrc_design.hpp"
#include "control/linear_bs3.hpp"
#include "control/mrc_law.hpp"
#include "control/state_space.hpp"
#include "daq.hpp"
#include "dds/dds.hpp"
#include "rt/spsc_ring.hpp"

namespace nanomrac::loop {

struct Sample {
  std::uint64_t k;
  double r, ym, y, u;
  std::uint32_t flags;
  std::uint64_t theta_seq;
};

struct PendingTheta {
  std::uint64_t seq = 0;
  std::uint64_t valid_from = 0;
  bool ok = false;
  std::uint64_t publish_ns = 0;  // estimator's publication time (CLOCK_MONOTONIC)
  control::ScaledTheta theta;
};

struct Summary {
  std::uint64_t samples = 0, overruns = 0, saturations = 0, theta_applied = 0, theta_refusals = 0, ring_drops = 0;
  std::uint64_t estimator_losses = 0;
  double rmse_um = 0.0, rmse_rel = 0.0, max_err_um = 0.0;
  double compute_p50_us = 0.0, compute_p99_us = 0.0, compute_max_us = 0.0;
  double theta_latency_p50_us = 0.0, theta_latency_p99_us = 0.0;  // estimator publish -> applied
  std::array<std::uint64_t, 8> late_hist{};
  std::string fault;  // empty: none
};

class LoopRunner {
 public:
  LoopRunner(const config::ServiceConfig& cfg, dds::Participant& part);
  /// Runs the experiment (or until SIGINT/SIGTERM or a fault). Returns 0, or 3 on a fault.
  int run();
  [[nodiscard]] const Summary& summary() const { return sum_; }

  /// One sample k on the RT thread: read ADC, apply a due theta_c, law, write DAC, push the
  /// sample. False on a fault (fault_ says which). Never allocates, locks or logs (tested).
  [[nodiscard]] bool tick(Daq& daq, std::uint64_t k) noexcept;
  /// Non-RT side: queue an accepted theta_c for the RT thread. False when the queue is full.
  bool offer_theta(const PendingTheta& p) noexcept { return thetas_.push(p); }
  /// Non-RT side: the next sample the RT thread produced.
  bool pop_sample(Sample& s) noexcept { return samples_.pop(s); }
  [[nodiscard]] std::uint64_t theta_sequence() const noexcept { return theta_seq_.load(); }

 private:
  void rt_loop(Daq& daq);
  void theta_thread();
  void publisher_thread();
  bool apply_due_theta(std::uint64_t k) noexcept;

  config::ServiceConfig cfg_;
  dds::Participant& part_;
  control::SylvesterMapper mapper_;
  control::ScaledTheta slots_[2];
  int slot_ = 0;
  control::MrcLaw law_;
  control::StateSpace wm_;
  control::LinearBs3 wm_step_;
  Eigen::VectorXd xm_;
  double h_;

  rt::SpscRing<Sample, 1 << 16> samples_;
  rt::SpscRing<PendingTheta, 256> thetas_;
  std::atomic<bool> done_{false};
  std::atomic<bool> estimator_alive_{true};
  std::atomic<std::uint64_t> k_{0}, theta_seq_{0}, refusals_{0}, drops_{0}, overruns_{0}, saturations_{0};
  std::atomic<std::uint64_t> last_theta_ns_{0};
  std::array<std::atomic<std::uint64_t>, 8> late_hist_{};
  std::array<std::atomic<std::uint64_t>, 64> compute_hist_{};  // log2 bins of ns
  std::atomic<std::uint64_t> compute_max_ns_{0};
  std::array<std::atomic<std::uint64_t>, 64> latency_hist_{};  // log2 bins of ns
  std::uint64_t next_due_seq_ = 1;
  std::uint64_t estimator_losses_ = 0;               // lockstep (RT thread)
  std::uint64_t estimator_losses_nonlockstep_ = 0;   // realtime/freerun (publisher thread)
  Summary sum_;
  std::string fault_;
  int fault_code_ = 0;
};

}  // namespace nanomrac::loop
