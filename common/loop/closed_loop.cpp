#include "loop/closed_loop.hpp"

#include <algorithm>
#include <cmath>
#include <stdexcept>
#include <string>

namespace nanomrac::loop {

const char* to_string(TickResult r) noexcept {
  switch (r) {
    case TickResult::kOk: return "ok";
    case TickResult::kNonFiniteInput: return "non-finite ADC sample";
    case TickResult::kNonFiniteOutput: return "non-finite control output";
  }
  return "?";
}

namespace {
control::ThetaC map_initial(const control::DesignSpec& spec, const control::PlantParameters& p) {
  control::SylvesterMapper mapper(spec);
  control::ThetaC t;
  const control::MapStatus m = mapper.map(p, t);
  if (m != control::MapStatus::kOk)
    throw std::invalid_argument(std::string("the initial estimate gives no theta_c: ") + control::to_string(m));
  const control::ThetaCheck c = mapper.check(p, t);
  if (c != control::ThetaCheck::kOk)
    throw std::invalid_argument(std::string("the initial estimate gives no usable theta_c: ") + control::to_string(c));
  return t;
}
}  // namespace

ClosedLoop::ClosedLoop(const CoreConfig& c, const control::PlantParameters& theta0)
    : cfg_((control::validate(c.spec), validate(c.run, true), c)),
      h_(1.0 / c.spec.fs),
      wn_(c.spec.omega_n()),
      theta0_(map_initial(c.spec, theta0)),
      slots_{control::to_scaled(theta0_, wn_), {}},
      law_(control::OutputFilter::from_spec(c.spec), h_, &slots_[0]),
      wm_(control::realize(control::reference_model(c.spec).Wm())),
      wm_step_(wm_.A, wm_.B, h_),
      xm_(Eigen::VectorXd::Zero(wm_.order())),
      cm_(wm_.C.row(0)),
      theta_ring_(std::make_unique<rt::SpscRing<ThetaUpdate, kThetaQueue>>()),
      thetas_(*theta_ring_) {
  if (c.output_limit_v) {
    if (!(*c.output_limit_v > 0.0))
      throw std::invalid_argument("DAC output limit = " + std::to_string(*c.output_limit_v) + " V must be > 0");
    law_.set_output_limits(-*c.output_limit_v, *c.output_limit_v, c.anti_windup);
  }
  if (c.harmonics < 0 || c.harmonics > control::HarmonicFeedforward::kMaxHarmonics)
    throw std::invalid_argument("harmonics = " + std::to_string(c.harmonics) + " is out of range [0, " +
                                std::to_string(control::HarmonicFeedforward::kMaxHarmonics) + "]");
  if (c.harmonics > 0)
    hff_.emplace(c.run.fr_hz, c.harmonics, c.harmonic_rate, control::reference_model(c.spec).Wm(), h_,
                 c.harmonic_first);
  if (c.excitation && c.excitation->empty()) throw std::invalid_argument("an identification run's excitation has no sample");
  if (c.open_loop && !c.excitation) throw std::invalid_argument("an open-loop core needs the run's excitation");
}

TickResult ClosedLoop::tick(std::uint64_t k, double y, LoopSample& out) noexcept {
  out.k = k;
  out.y = y;
  out.flags = 0;
  out.applied_publish_ns = 0;
  for (const ThetaUpdate* p = thetas_.peek(); p; p = thetas_.peek()) {
    if (cfg_.policy == ApplyPolicy::kAtValidFrom && p->valid_from > k) break;
    slots_[slot_ ^ 1] = p->theta;
    slot_ ^= 1;
    law_.set_theta(&slots_[slot_]);
    seq_ = p->seq;
    ++applied_;
    out.flags |= kFlagThetaApplied;
    out.applied_publish_ns = p->publish_ns;
    thetas_.drop();
  }
  out.theta_seq = seq_;
  if (const std::vector<double>* x = cfg_.excitation.get(); x && cfg_.open_loop) {
    out.r = (*x)[std::min<std::size_t>(k, x->size() - 1)];
    out.ym = y;
    out.u = out.r;
    return std::isfinite(y) ? TickResult::kOk : TickResult::kNonFiniteInput;
  }
  const double r = cfg_.excitation ? (*cfg_.excitation)[std::min<std::size_t>(k, cfg_.excitation->size() - 1)]
                   : cfg_.trajectory ? cfg_.trajectory->reference(k, cfg_.axis)
                                     : reference(cfg_.run, static_cast<double>(k) * h_);
  out.r = r;
  out.ym = cm_.dot(xm_);
  if (!std::isfinite(y)) {
    out.u = 0.0;
    return TickResult::kNonFiniteInput;
  }
  const double r_law = hff_ ? r + hff_->step(y - out.ym) : r;
  out.u = law_.step(r_law, y);
  wm_step_.step(xm_, &r);
  return std::isfinite(out.u) ? TickResult::kOk : TickResult::kNonFiniteOutput;
}

void validate_theta_schedule(int theta_delay, int map_every) {
  const long in_flight = theta_delay / std::max(1, map_every) + 1;
  if (in_flight > static_cast<long>(ClosedLoop::kThetaQueue))
    throw std::invalid_argument("estimator.theta_delay / map_every = " + std::to_string(in_flight - 1) +
                                " theta_c in flight exceeds " + std::to_string(ClosedLoop::kThetaQueue - 1) +
                                ": shorten theta_delay or map less often");
}

}  // namespace nanomrac::loop
