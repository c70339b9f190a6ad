// mrac-estimator: sample blocks -> pre-filters -> adaptive law -> theta_c every N
// samples, published with valid_from = k + D (the loop applies it exactly there in
// lockstep). The mapping schedule is tied to the absolute sample index ((k + 1) % N == 0,
// sequence number (k + 1) / N), so a restarted estimator publishes on the same schedule.
// A refused theta_c is replaced by the last good one under the new sequence number, so
// the loop always gets one per slot.
//
// Joining a run under way (first sample k > 0), it warms up for 1 s before publishing.
// Gap policy: a missing range of sample indices is counted and skipped; the filters
// carry on from the next sample with the last DAC value seen (their transient decays in
// a few ms). The estimator may lag by up to the QoS history (64 blocks = 0.32 s).
#include <chrono>

#include "dds/dds.hpp"
#include "estimation/estimator.hpp"
#include "idl/nanomracPubSubTypes.h"
#include "rt/rt_bootstrap.hpp"
#include "service_main.hpp"
#include "sim/experiment.hpp"

namespace msg = nanomrac::msg;
namespace nd = nanomrac::dds;
namespace nc = nanomrac::control;
using namespace std::chrono_literals;

namespace {
msg::ControllerParams to_msg(std::uint64_t seq, std::uint64_t valid_from, const nc::ThetaC& t,
                             const nc::PlantParameters& p) {
  msg::ControllerParams m;
  m.sequence_number(seq);
  m.valid_from(valid_from);
  for (int i = 0; i < 6; ++i) {
    m.theta1()[i] = t.theta1[i];
    m.theta2()[i] = t.theta2[i];
  }
  m.theta3(t.theta3);
  m.c0(t.c0);
  m.b0_hat(p.b0);
  m.a1_hat(p.a1);
  m.a0_hat(p.a0);
  m.publish_ns(static_cast<std::uint64_t>(nanomrac::rt::PeriodicClock::now_ns()));
  return m;
}
}  // namespace

int main(int argc, char** argv) {
  CLI::App app{"mrac-estimator — nanomrac's adaptive law and theta_p -> theta_c mapping over DDS"};
  nanomrac::services::CommonArgs args;
  nanomrac::services::add_common(app, args);
  CLI11_PARSE(app, argc, argv);
  nanomrac::config::ServiceConfig cfg;
  if (!nanomrac::services::load(args, cfg, "mrac-estimator")) return 2;
  nanomrac::services::install_signal_handlers();
  try {
    const auto& ec = cfg.sim.estimator;
    const std::uint64_t n = static_cast<std::uint64_t>(ec.map_every);
    const std::uint64_t d = static_cast<std::uint64_t>(cfg.sim.theta_delay);
    nanomrac::estimation::Estimator est(ec, nanomrac::sim::initial_estimate(cfg.sim));
    nd::Participant part(cfg.domain, "mrac-estimator", cfg.participant_profile());
    nd::Reader<msg::SampleBlock, msg::SampleBlockPubSubType> blocks(part, "nanomrac/samples", "samples_reader");
    nd::Writer<msg::ControllerParams, msg::ControllerParamsPubSubType> theta(part, "nanomrac/theta_c", "theta_writer");
    nd::Writer<msg::Estimates, msg::EstimatesPubSubType> estimates(part, "nanomrac/estimates", "samples_writer");
    nd::Reader<msg::Configuration, msg::ConfigurationPubSubType> loop_config(part, "nanomrac/config", "state_reader");
    const msg::Configuration mine = nanomrac::services::to_msg(cfg);
    spdlog::info("mrac-estimator: domain {}, {} law, map every {} samples, valid_from = k + {}", part.domain(),
                 nanomrac::estimation::to_string(ec.law.kind), n, d);

    // Joining a run that is under way, the filters start from zero against signals that
    // are not: their transient would give wild estimates. Publish nothing for this long
    // (the loop keeps the last good theta_c meanwhile).
    const std::uint64_t warmup = static_cast<std::uint64_t>(std::llround(1.0 * ec.spec.fs));
    std::uint64_t quiet_until = 0;
    msg::SampleBlock b;
    std::uint64_t expected = UINT64_MAX, gaps = 0, published = 0;
    double u_prev = 0.0;
    bool first = true;
    msg::Configuration lc;
    while (!nanomrac::services::g_stop.load()) {
      if (loop_config.take(lc)) {
        const std::string diff = nanomrac::services::estimator_mismatch(lc, mine);
        if (!diff.empty()) {
          spdlog::error("mrac-estimator: configuration differs from the running mrac-loop's ({}); "
                        "refusing to run a different experiment",
                        diff);
          return 2;
        }
      }
      if (!blocks.take(b, 100ms)) continue;
      for (std::uint32_t i = 0; i < b.count(); ++i) {
        const std::uint64_t k = b.first_k() + i;
        if (first) {
          first = false;
          if (k != 0) {
            quiet_until = k + warmup;
            spdlog::info("mrac-estimator: joined the run at sample {}; warming up until sample {}", k, quiet_until);
          }
        } else if (k != expected) {
          ++gaps;
          spdlog::warn("mrac-estimator: gap in the samples: expected {}, got {} (gap {} skipped)", expected, k, gaps);
        }
        expected = k + 1;
        (void)est.step(u_prev, b.y()[i]);
        u_prev = b.u()[i];
        if ((k + 1) % n != 0 || k < quiet_until) continue;
        // A slot of the absolute schedule: publish the theta_c in force after this sample.
        const std::uint64_t seq = (k + 1) / n;
        theta.write(to_msg(seq, k + d, est.theta_c(), est.estimate()));
        msg::Estimates e;
        const nc::PlantParameters p = est.estimate();
        e.k(k);
        e.b0(p.b0);
        e.a1(p.a1);
        e.a0(p.a0);
        e.normalised_error(est.law().normalised_error());
        e.theta_sequence(seq);
        e.refusals(est.refusals());
        e.gaps(gaps);
        estimates.write(e);
        ++published;
      }
    }
    const nc::PlantParameters p = est.estimate();
    spdlog::info("mrac-estimator: stopped; {} theta_c published, {} refused, {} gaps; estimate b0 {:.6g}, a1 {:.6g}, a0 {:.6g}",
                 published, est.refusals(), gaps, p.b0, p.a1, p.a0);
    return 0;
  } catch (const std::exception& e) {
    spdlog::error("mrac-estimator: {}", e.what());
    return 1;
  }
}
