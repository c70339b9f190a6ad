#include "loop.hpp"

#include <cmath>
#include <thread>

#include <spdlog/spdlog.h>

#include "control/linear_bs3.hpp"
#include "control/state_space.hpp"
#include "idl/nanomracPubSubTypes.h"
#include "rt/rt_bootstrap.hpp"
#include "service_main.hpp"
#include "sim/experiment.hpp"

namespace nanomrac::loop {

namespace {
using Clock = config::LoopSettings::Clock;

int late_bin(std::int64_t late_ns) noexcept {
  const double us = static_cast<double>(late_ns) * 1e-3;
  static constexpr double kEdges[7] = {1, 2, 5, 10, 25, 50, 100};
  for (int i = 0; i < 7; ++i)
    if (us < kEdges[i]) return i;
  return 7;
}

int log2_bin(std::uint64_t ns) noexcept {
  int b = 0;
  while (ns > 1 && b < 63) {
    ns >>= 1;
    ++b;
  }
  return b;
}

double percentile_us(const std::array<std::atomic<std::uint64_t>, 64>& h, double q) {
  std::uint64_t total = 0;
  for (const auto& b : h) total += b.load();
  if (total == 0) return 0.0;
  const double want = q * static_cast<double>(total);
  std::uint64_t acc = 0;
  for (int i = 0; i < 64; ++i) {
    acc += h[i].load();
    if (static_cast<double>(acc) >= want) return std::ldexp(1.5, i) * 1e-3;  // bin centre, ns -> us
  }
  return 0.0;
}
}  // namespace

LoopRunner::LoopRunner(const config::ServiceConfig& cfg, dds::Participant& part)
    : cfg_(cfg),
      part_(part),
      mapper_(cfg.sim.estimator.spec),
      law_(control::OutputFilter::from_spec(cfg.sim.estimator.spec), 1.0 / cfg.sim.estimator.spec.fs, &slots_[0]),
      wm_(control::realize(control::reference_model(cfg.sim.estimator.spec).Wm())),
      wm_step_(wm_.A, wm_.B, 1.0 / cfg.sim.estimator.spec.fs),
      xm_(Eigen::VectorXd::Zero(wm_.order())),
      h_(1.0 / cfg.sim.estimator.spec.fs) {
  control::ThetaC theta0;
  const control::PlantParameters p0 = sim::initial_estimate(cfg.sim);
  if (mapper_.map(p0, theta0) != control::MapStatus::kOk || mapper_.check(p0, theta0) != control::ThetaCheck::kOk)
    throw std::invalid_argument("the initial estimate gives no usable theta_c");
  slots_[0] = control::to_scaled(theta0, mapper_.omega_n());
  law_.set_theta(&slots_[0]);
  const twin::TwinParams tp = sim::twin_params(cfg.sim);
  if (cfg.sim.anti_windup && tp.mode == twin::TwinParams::Mode::kTwin) {
    const double lim = std::min(tp.dac_range_v * tp.amp_gain, tp.amp_limit_v);
    law_.set_output_limits(-lim, lim, true);
  }
}

bool LoopRunner::apply_due_theta(std::uint64_t k) noexcept {
  const bool lockstep = cfg_.loop.clock == Clock::kLockstep;
  const std::uint64_t n = static_cast<std::uint64_t>(cfg_.sim.estimator.map_every);
  const std::uint64_t d = static_cast<std::uint64_t>(cfg_.sim.theta_delay);
  bool applied = false;
  for (;;) {
    const PendingTheta* p = thetas_.peek();
    if (p) {
      // lockstep and freerun: never before valid_from (late ones at once); realtime: at the
      // first tick after arrival, as the design card specifies.
      if (p->valid_from > k && cfg_.loop.clock != Clock::kRealtime) break;
      if (p->ok) {
        if (p->publish_ns) {
          const std::int64_t lat = rt::PeriodicClock::now_ns() - static_cast<std::int64_t>(p->publish_ns);
          latency_hist_[log2_bin(static_cast<std::uint64_t>(std::max<std::int64_t>(0, lat)))].fetch_add(
              1, std::memory_order_relaxed);
        }
        slots_[slot_ ^ 1] = p->theta;
        slot_ ^= 1;
        law_.set_theta(&slots_[slot_]);
        theta_seq_.store(p->seq, std::memory_order_relaxed);
        applied = true;
      }
      if (p->seq >= next_due_seq_) next_due_seq_ = p->seq + 1;
      if (!estimator_alive_.load(std::memory_order_relaxed)) estimator_alive_.store(true);
      thetas_.drop();
      continue;
    }
    // Lockstep: a theta_c is due at seq N - 1 + D; wait for it (bounded).
    if (!lockstep || !estimator_alive_.load(std::memory_order_relaxed) || k < next_due_seq_ * n - 1 + d) break;
    const std::int64_t give_up = rt::PeriodicClock::now_ns() + std::int64_t{cfg_.loop.estimator_timeout_ms} * 1000000;
    // Lockstep only (not the hard-real-time mode): yield the CPU to the estimator.
    while (!thetas_.peek() && rt::PeriodicClock::now_ns() < give_up && !services::g_stop.load())
      std::this_thread::sleep_for(std::chrono::microseconds(20));
    if (!thetas_.peek()) {
      estimator_alive_.store(false);
      ++estimator_losses_;
      break;
    }
  }
  return applied;
}

bool LoopRunner::tick(Daq& daq, std::uint64_t k) noexcept {
  const auto& e = cfg_.sim.experiment;
  const std::int64_t t0 = rt::PeriodicClock::now_ns();
  double y = 0.0;
  if (daq.read(y) != DaqResult::kOk) {
    fault_code_ = msg::FAULT_DAQ_ERROR;
    return false;
  }
  const bool applied = apply_due_theta(k);
  const double r = sim::triangle(static_cast<double>(k) * h_, e.amplitude_um, e.fr_hz);
  const double ym = wm_.C.row(0).dot(xm_);
  const double u = law_.step(r, y);
  const DaqResult wr = daq.write(u);
  const std::int64_t t1 = rt::PeriodicClock::now_ns();
  wm_step_.step(xm_, &r);
  if (wr != DaqResult::kOk) {
    fault_code_ = wr == DaqResult::kTimeout ? msg::FAULT_DAQ_TIMEOUT : msg::FAULT_DAQ_ERROR;
    return false;
  }
  if (!std::isfinite(u) || !std::isfinite(y)) {
    fault_code_ = msg::FAULT_DIVERGED;
    return false;
  }
  const bool sat = daq.saturated();
  if (sat) saturations_.fetch_add(1, std::memory_order_relaxed);
  const std::uint64_t dt = static_cast<std::uint64_t>(std::max<std::int64_t>(0, t1 - t0));
  compute_hist_[log2_bin(dt)].fetch_add(1, std::memory_order_relaxed);
  if (dt > compute_max_ns_.load(std::memory_order_relaxed)) compute_max_ns_.store(dt, std::memory_order_relaxed);
  const Sample s{k, r, ym, y, u,
                 static_cast<std::uint32_t>((sat ? msg::kFlagDacSaturated : 0u) | (applied ? msg::kFlagThetaApplied : 0u)),
                 theta_seq_.load(std::memory_order_relaxed)};
  if (!samples_.push(s)) drops_.fetch_add(1, std::memory_order_relaxed);
  k_.store(k + 1, std::memory_order_relaxed);
  return true;
}

void LoopRunner::rt_loop(Daq& daq) {
  const double fs = cfg_.sim.estimator.spec.fs;
  const std::uint64_t n = static_cast<std::uint64_t>(std::llround(cfg_.sim.experiment.duration_s * fs));
  const bool realtime = cfg_.loop.clock == Clock::kRealtime;
  rt::PeriodicClock clock(static_cast<std::int64_t>(std::llround(1e9 / fs)),
                          static_cast<std::int64_t>(cfg_.loop.rt.spin_us * 1e3));
  if (realtime) {
    const rt::RtReport rep = rt::apply(cfg_.loop.rt);
    for (const auto& w : rep.warnings) spdlog::warn("mrac-loop: real time not fully granted: {}", w);
  }
  if (daq.start() != DaqResult::kOk) {
    fault_ = "DAQ did not start (no plant?)";
    fault_code_ = msg::FAULT_DAQ_TIMEOUT;
    return;
  }
  if (realtime) clock.start();
  for (std::uint64_t k = 0; k < n && !services::g_stop.load(std::memory_order_relaxed); ++k) {
    if (realtime) {
      const std::int64_t late = clock.wait();
      late_hist_[late_bin(late)].fetch_add(1, std::memory_order_relaxed);
    }
    if (!tick(daq, k)) {
      // Off the RT path from here on: describing the fault may allocate.
      switch (fault_code_) {
        case msg::FAULT_DAQ_TIMEOUT:
          fault_ = "DAQ timeout: no ADC sample from the plant within " + std::to_string(cfg_.loop.daq_timeout_ms) + " ms";
          break;
        case msg::FAULT_DIVERGED: fault_ = "non-finite signal at sample " + std::to_string(k); break;
        default: fault_ = "DAQ read or write failed at sample " + std::to_string(k);
      }
      break;
    }
  }
  if (realtime) overruns_.store(clock.overruns());
  daq.safe(cfg_.loop.safe_u);
}

void LoopRunner::theta_thread() {
  dds::Reader<msg::ControllerParams, msg::ControllerParamsPubSubType> reader(part_, "nanomrac/theta_c", "theta_reader");
  msg::ControllerParams m;
  double last_c0 = 0.0, last_b0 = 0.0, last_a0 = 0.0;
  while (!done_.load()) {
    if (!reader.take(m, std::chrono::microseconds(50000))) continue;
    PendingTheta p;
    p.seq = m.sequence_number();
    p.valid_from = m.valid_from();
    control::ThetaC t;
    for (int i = 0; i < 6; ++i) {
      t.theta1[i] = m.theta1()[i];
      t.theta2[i] = m.theta2()[i];
    }
    t.theta3 = m.theta3();
    t.c0 = m.c0();
    const control::PlantParameters est{m.b0_hat(), m.a1_hat(), m.a0_hat()};
    const control::ThetaCheck c = mapper_.check(est, t);
    // Absurd jump: c0, or the estimate's b0 or a0 (a1 is too poorly identified to judge),
    // changing by more than half at once.
    auto jumped = [](double now, double before) { return before != 0.0 && !(std::abs(now / before - 1.0) <= 0.5); };
    const bool jump = jumped(t.c0, last_c0) || jumped(est.b0, last_b0) || jumped(est.a0, last_a0);
    // A valid_from far beyond the schedule would hold every later theta_c behind it.
    const std::uint64_t horizon = k_.load() + 100 * static_cast<std::uint64_t>(cfg_.sim.theta_delay) + 1000000;
    const bool late = p.valid_from > horizon;
    p.ok = c == control::ThetaCheck::kOk && !jump && !late;
    if (!p.ok) {
      // Refused: counted and dropped; the last good theta_c stays in force.
      refusals_.fetch_add(1);
      spdlog::warn("mrac-loop: theta_c {} refused: {}", p.seq,
                   jump ? "absurd jump (c0, b0 or a0 by more than 50 %)" : late ? "valid_from beyond the schedule" : control::to_string(c));
      continue;
    }
    p.theta = control::to_scaled(t, mapper_.omega_n());
    p.publish_ns = m.publish_ns();
    if (!estimator_alive_.exchange(true) && cfg_.loop.clock != Clock::kLockstep)
      spdlog::info("mrac-loop: theta_c again: estimator back");
    last_c0 = t.c0;
    last_b0 = est.b0;
    last_a0 = est.a0;
    last_theta_ns_.store(static_cast<std::uint64_t>(rt::PeriodicClock::now_ns()));
    while (!offer_theta(p) && !done_.load()) std::this_thread::sleep_for(std::chrono::microseconds(100));
  }
}

void LoopRunner::publisher_thread() {
  dds::Writer<msg::SampleBlock, msg::SampleBlockPubSubType> blocks(part_, "nanomrac/samples", "samples_writer");
  dds::Writer<msg::LoopStatus, msg::LoopStatusPubSubType> status(part_, "nanomrac/loop/status", "status_writer");
  msg::SampleBlock b;
  b.count(0);
  const double fs = cfg_.sim.estimator.spec.fs;
  const std::uint64_t n = static_cast<std::uint64_t>(std::llround(cfg_.sim.experiment.duration_s * fs));
  const std::uint64_t last_second = n > static_cast<std::uint64_t>(fs) ? n - static_cast<std::uint64_t>(fs) : 0;
  double sse = 0, ssr = 0, emax = 0;
  std::uint64_t nlast = 0;
  auto next_status = std::chrono::steady_clock::now();
  auto flush = [&] {
    if (b.count() == 0) return;
    blocks.write(b);
    b.count(0);
  };
  Sample s{};
  for (;;) {
    const bool finished = done_.load();
    bool any = false;
    while (samples_.pop(s)) {
      any = true;
      if (b.count() == 0) b.first_k(s.k);
      const std::uint32_t i = b.count();
      b.r()[i] = s.r;
      b.y_m()[i] = s.ym;
      b.y()[i] = s.y;
      b.u()[i] = s.u;
      b.flags()[i] = s.flags;
      b.theta_sequence(s.theta_seq);
      b.count(i + 1);
      if (b.count() == msg::kBlockSamples) flush();
      if (s.k >= last_second) {
        const double e = s.y - s.ym;
        sse += e * e;
        ssr += s.r * s.r;
        emax = std::max(emax, std::abs(e));
        ++nlast;
      }
    }
    const auto now = std::chrono::steady_clock::now();
    // Outside lockstep the estimator is lost when no theta_c came for estimator_timeout_ms
    // (in lockstep the RT thread decides, when one is due).
    if (cfg_.loop.clock != Clock::kLockstep) {
      const std::uint64_t last = last_theta_ns_.load();
      const std::uint64_t nowns = static_cast<std::uint64_t>(rt::PeriodicClock::now_ns());
      if (last > 0 && nowns - last > static_cast<std::uint64_t>(cfg_.loop.estimator_timeout_ms) * 1000000u &&
          estimator_alive_.exchange(false)) {
        ++estimator_losses_nonlockstep_;
        spdlog::warn("mrac-loop: no theta_c for {} ms: estimator lost, running on the last good one",
                     cfg_.loop.estimator_timeout_ms);
      }
    }
    if (now >= next_status || finished) {
      next_status = now + std::chrono::milliseconds(cfg_.loop.status_period_ms);
      msg::LoopStatus st;
      st.k(k_.load());
      st.state(finished ? (fault_code_ ? msg::LOOP_FAULT : msg::LOOP_STOPPED) : msg::LOOP_RUNNING);
      st.fault(static_cast<msg::FaultCode>(fault_code_));
      st.ticks(k_.load());
      st.overruns(overruns_.load());
      for (int i = 0; i < 8; ++i) st.late_hist()[i] = late_hist_[i].load();
      st.compute_p50_us(percentile_us(compute_hist_, 0.5));
      st.compute_p99_us(percentile_us(compute_hist_, 0.99));
      st.compute_max_us(static_cast<double>(compute_max_ns_.load()) * 1e-3);
      st.saturations(saturations_.load());
      st.theta_sequence(theta_seq_.load());
      st.theta_refusals(refusals_.load());
      st.ring_drops(drops_.load());
      st.estimator_alive(estimator_alive_.load());
      status.write(st);
    }
    if (finished && !any) break;
    if (!any) std::this_thread::sleep_for(std::chrono::microseconds(500));
  }
  flush();
  // Let reliable readers fetch the last blocks before the writer goes away.
  blocks.get()->wait_for_acknowledgments(eprosima::fastrtps::Duration_t(2, 0));
  if (nlast) {
    sum_.rmse_um = std::sqrt(sse / nlast);
    sum_.rmse_rel = sum_.rmse_um / std::sqrt(ssr / nlast);
    sum_.max_err_um = emax;
  }
}

int LoopRunner::run() {
  std::unique_ptr<Daq> daq;
  if (cfg_.loop.daq == config::LoopSettings::Daq::kTwin)
    daq = std::make_unique<TwinDaq>(sim::twin_params(cfg_.sim));
  else
    daq = std::make_unique<DdsDaq>(part_, std::chrono::milliseconds(cfg_.loop.daq_timeout_ms));
  std::thread th([this] { theta_thread(); });
  std::thread pub([this] { publisher_thread(); });
  std::thread rt([this, &daq] { rt_loop(*daq); });
  rt.join();
  done_.store(true);
  th.join();
  pub.join();
  sum_.samples = k_.load();
  sum_.overruns = overruns_.load();
  sum_.saturations = saturations_.load();
  sum_.theta_applied = theta_seq_.load();
  sum_.theta_refusals = refusals_.load();
  sum_.ring_drops = drops_.load();
  sum_.estimator_losses = estimator_losses_ + estimator_losses_nonlockstep_;
  sum_.compute_p50_us = percentile_us(compute_hist_, 0.5);
  sum_.compute_p99_us = percentile_us(compute_hist_, 0.99);
  sum_.compute_max_us = static_cast<double>(compute_max_ns_.load()) * 1e-3;
  sum_.theta_latency_p50_us = percentile_us(latency_hist_, 0.5);
  sum_.theta_latency_p99_us = percentile_us(latency_hist_, 0.99);
  for (int i = 0; i < 8; ++i) sum_.late_hist[i] = late_hist_[i].load();
  sum_.fault = fault_;
  return fault_.empty() ? 0 : 3;
}

}  // namespace nanomrac::loop
