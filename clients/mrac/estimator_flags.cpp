#include "estimator_flags.hpp"

#include <sstream>
#include <stdexcept>

namespace nanomrac::cli {

Eigen::Vector3d parse_triple(const std::string& s, const char* flag) {
  Eigen::Vector3d g;
  char c1 = 0, c2 = 0;
  std::istringstream is(s);
  if (!(is >> g[0] >> c1 >> g[1] >> c2 >> g[2]) || c1 != ',' || c2 != ',' || !is.eof())
    throw std::invalid_argument(std::string(flag) + " = '" + s +
                                "': expected three comma-separated numbers (b0, a1, a0 order), e.g. 5e6,5e1,5e7");
  return g;
}

namespace {
void parse_band(const std::string& s, double& lo, double& hi) {
  char c = 0;
  std::istringstream is(s);
  if (!(is >> lo >> c >> hi) || c != ':' || !is.eof())
    throw std::invalid_argument("--w1 = '" + s + "': expected LO:HI in Hz, e.g. 475:900");
}
}  // namespace

void add_estimator_flags(CLI::App* s, EstimatorFlags& c, FlagDefaults defaults) {
  const bool shown = defaults == FlagDefaults::kShown;
  auto opt = [&](const char* flag, auto& value, const std::string& help) {
    CLI::Option* o = s->add_option(flag, value, shown ? help : help + " (default: the recorded value)");
    if (shown) o->capture_default_str();
  };
  opt("--initial-estimate-scale", c.initial_scale, "initial theta_hat = X x the true no-payload values");
  s->add_option("--initial-estimate", c.initial_estimate, "initial theta_hat as b0,a1,a0 (overrides the scale)");
  opt("--prefilter", c.prefilter, "paper (Wp = W1 + k2 W2, eq. 11) | none (a low-pass)");
  opt("--law", c.law, "integral | gradient | least-squares");
  opt("--map-every", c.map_every, "samples between theta_p -> theta_c mappings (1 = every sample)");
  opt("--kappa", c.kappa, "forgetting factor kappa (1/s)");
  opt("--alpha0", c.alpha0, "normalisation constant alpha0");
  opt("--gamma", c.gamma, "adaptive gains g_b0,g_a1,g_a0 (diagonal of Gamma)");
  s->add_flag("--projection", c.projection,
              std::string("project the estimates onto physical bounds") + (shown ? "" : " (default: the recorded value)"));
  opt("--dead-zone", c.dead_zone, "adaptation dead zone on |eps| m (0: off)");
  opt("--k2", c.k2, "pre-filter gain k2 of W2");
  opt("--w1", c.w1, "pre-filter band W1, LO:HI in Hz");
}

void apply_estimator_flags(const CLI::App* sub, const EstimatorFlags& c, bool all, estimation::EstimatorConfig& e,
                           loop::RunSpec& run) {
  auto given = [&](const char* flag) { return all || sub->count(flag) > 0; };
  if (given("--initial-estimate-scale")) run.initial_estimate_scale = c.initial_scale;
  if (!c.initial_estimate.empty()) {
    const Eigen::Vector3d v = parse_triple(c.initial_estimate, "--initial-estimate");
    run.initial_estimate = control::PlantParameters{v[0], v[1], v[2]};
  } else if (sub->count("--initial-estimate-scale")) {
    run.initial_estimate.reset();
  }
  if (given("--prefilter")) e.prefilter.kind = estimation::parse_prefilter_kind(c.prefilter);
  if (given("--k2")) e.prefilter.k2 = c.k2;
  if (given("--w1")) parse_band(c.w1, e.prefilter.w1_lo_hz, e.prefilter.w1_hi_hz);
  if (given("--law")) e.law.kind = estimation::parse_law_kind(c.law);
  if (given("--kappa")) e.law.kappa = c.kappa;
  if (given("--alpha0")) e.law.alpha0 = c.alpha0;
  if (given("--gamma")) e.law.gamma = parse_triple(c.gamma, "--gamma");
  if (given("--projection")) e.law.projection = c.projection;
  if (given("--dead-zone")) e.law.dead_zone = c.dead_zone;
  if (given("--map-every")) e.map_every = c.map_every;
}

}  // namespace nanomrac::cli
