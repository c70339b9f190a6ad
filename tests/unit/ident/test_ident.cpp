// Identification (issue 24): the excitations, the measured response against closed forms, the
// fit against known models, and the twin measured as a lab would (its true parameters known).
#include <gtest/gtest.h>

#include <cmath>
#include <complex>
#include <cstdio>
#include <set>

#include <unsupported/Eigen/FFT>

#include "ident/excitation.hpp"
#include "ident/fit.hpp"
#include "ident/frf.hpp"
#include "sim/ident.hpp"

namespace ni = nanomrac::ident;
namespace ns = nanomrac::sim;
using C = std::complex<double>;
constexpr double kPi = 3.14159265358979323846;

namespace {

double db(C a) { return 20.0 * std::log10(std::abs(a)); }
double deg(C a) { return std::arg(a) * 180.0 / kPi; }

ni::ExcitationSpec spec(ni::ExcitationKind k) {
  ni::ExcitationSpec s;
  s.kind = k;
  s.amplitude = 1.0;
  s.f_lo_hz = 20.0;
  s.f_hi_hz = 2000.0;
  s.period = 8192;
  s.periods = k == ni::ExcitationKind::kNoise ? 16 : 4;
  s.lines = 40;
  s.cycles = 6;
  s.settle_s = 0.02;
  return s;
}

const ni::ExcitationKind kKinds[] = {ni::ExcitationKind::kNoise, ni::ExcitationKind::kChirp, ni::ExcitationKind::kPrbs,
                                     ni::ExcitationKind::kMultisine, ni::ExcitationKind::kSine};

}  // namespace

TEST(Excitation, PrbsTapsGiveMaximalLengthSequences) {
  for (int bits = 2; bits <= 20; ++bits) {
    const std::uint32_t taps = ni::maximal_taps(bits);
    std::set<std::uint32_t> seen;
    std::uint32_t reg = 1;
    for (std::uint32_t k = 0; k < (1u << bits) - 1u; ++k) {
      seen.insert(reg);
      reg = (reg & 1u) ? (reg >> 1) ^ taps : reg >> 1;
    }
    EXPECT_EQ(reg, 1u) << bits;
    EXPECT_EQ(seen.size(), (1u << bits) - 1u) << bits << " bits: every non-zero state once";
  }
}

TEST(Excitation, NoiseIsWithinItsBandAndPeak) {
  ni::ExcitationSpec s = spec(ni::ExcitationKind::kNoise);
  s.offset = 0.5;
  s.amplitude = 2.0;
  const ni::Excitation x = ni::make_excitation(s);
  double peak = 0.0;
  for (double v : x.x) peak = std::max(peak, std::abs(v - 0.5));
  EXPECT_NEAR(peak, 2.0, 1e-12);
  std::vector<double> e(x.x);
  for (double& v : e) v -= 0.5;
  Eigen::FFT<double> fft;
  std::vector<C> X;
  fft.fwd(X, e);
  const double n = static_cast<double>(e.size());
  double in = 0.0, out = 0.0;
  for (std::size_t b = 1; b < e.size() / 2; ++b) {
    const double f = b * s.fs / n;
    (f >= s.f_lo_hz && f <= s.f_hi_hz ? in : out) += std::norm(X[b]);
  }
  EXPECT_LT(out, 1e-20 * in) << "no power outside [f_lo, f_hi]";
}

TEST(Excitation, BadValuesAreNamed) {
  ni::ExcitationSpec s = spec(ni::ExcitationKind::kNoise);
  s.f_hi_hz = 30000.0;
  try {
    ni::make_excitation(s);
    FAIL();
  } catch (const std::invalid_argument& e) {
    EXPECT_NE(std::string(e.what()).find("f_hi_hz = 30000 Hz"), std::string::npos) << e.what();
  }
  EXPECT_THROW(ni::parse_excitation_kind("pink"), std::invalid_argument);
  s = spec(ni::ExcitationKind::kSine);
  s.cycles = 1;
  EXPECT_THROW(ni::make_excitation(s), std::invalid_argument);
}

// A first-order discrete system, y_k = a y_{k-1} + b u_{k-1}: H(z) = b z^-1 / (1 - a z^-1) exactly.
TEST(Response, EveryExcitationMeasuresADiscreteSystemAsItsClosedForm) {
  const double a = 0.97, b = 0.4;
  for (auto kind : kKinds) {
    const ni::Excitation x = ni::make_excitation(spec(kind));
    std::vector<double> y(x.x.size());
    for (std::size_t k = 1; k < y.size(); ++k) y[k] = a * y[k - 1] + b * x.x[k - 1];
    const ni::FrequencyResponse r = ni::estimate_response(x, x.x, y);
    ASSERT_GT(r.f_hz.size(), 20u) << ni::to_string(kind);
    double worst_db = 0.0, worst_deg = 0.0, worst_coh = 1.0;
    for (std::size_t j = 0; j < r.f_hz.size(); ++j) {
      const C z = std::exp(C(0.0, 2.0 * kPi * r.f_hz[j] / x.spec.fs));
      const C h = b / z / (1.0 - a / z);
      worst_db = std::max(worst_db, std::abs(db(r.h[j] / h)));
      worst_deg = std::max(worst_deg, std::abs(deg(r.h[j] / h)));
      worst_coh = std::min(worst_coh, r.coherence[j]);
    }
    std::printf("%-9s %zu lines: worst %.2e dB %.2e deg, coherence >= %.6f\n", ni::to_string(kind), r.f_hz.size(), worst_db,
                worst_deg, worst_coh);
    const double tol = kind == ni::ExcitationKind::kNoise ? 0.05 : 1e-6;  // Welch's leakage; the others exact
    EXPECT_LT(worst_db, tol) << ni::to_string(kind);
    EXPECT_LT(worst_deg, 10 * tol) << ni::to_string(kind);
    EXPECT_GT(worst_coh, kind == ni::ExcitationKind::kNoise ? 0.98 : 0.999999) << ni::to_string(kind);
  }
}

TEST(Fit, RecoversAKnownModelWithItsHigherMode) {
  ni::Model m;
  m.stage = {2.33e6, 131.0, 21.9e6};
  m.modes = {{2350.0, 0.02, 0.0015}};
  ni::FrequencyResponse r;
  for (int i = 0; i < 300; ++i) {
    const double f = 10.0 * std::pow(400.0, i / 299.0);
    r.f_hz.push_back(f);
    r.h.push_back(ni::model_response(m, f));
    r.coherence.push_back(0.999);
  }
  ni::FitOptions o;
  const ni::FitResult f = ni::fit_response(r, o);
  std::printf("b0 %.6g a1 %.6g a0 %.6g modes %zu rms %.2e dB\n", f.b0.value, f.a1.value, f.a0.value, f.modes.size(), f.rms_db);
  EXPECT_NEAR(f.b0.value / m.stage.b0, 1.0, 1e-6);
  EXPECT_NEAR(f.a1.value / m.stage.a1, 1.0, 1e-6);
  EXPECT_NEAR(f.a0.value / m.stage.a0, 1.0, 1e-6);
  ASSERT_EQ(f.modes.size(), 1u);
  EXPECT_NEAR(f.modes[0].f_hz.value, 2350.0, 1e-3);
}

namespace {

// The twin's true parameters are Table I's (without payload here); at 2 V of the amplifier's
// output (below its first play operator's threshold, 2.34 V) it is linear but for its noise.
ni::ExcitationSpec twin_spec(ni::ExcitationKind k) {
  ni::ExcitationSpec s = spec(k);
  s.amplitude = 2.0;
  s.periods = k == ni::ExcitationKind::kNoise ? 64 : k == ni::ExcitationKind::kChirp ? 32 : 16;
  s.lines = 60;
  s.cycles = 40;
  s.settle_s = 0.1;  // > 6 time constants of the first mode (1 / (zeta w0) = 15 ms)
  return s;
}

struct Overlay {
  double db = 0.0, deg = 0.0;
  int lines = 0;
};
/// The measurement against the twin's linear model up to 2 kHz, on the lines whose coherence
/// is at least min_coherence.
Overlay overlay(const ns::IdentConfig& c, const ns::IdentResult& r, double min_coherence) {
  Overlay o;
  for (std::size_t j = 0; j < r.response.f_hz.size(); ++j) {
    if (r.response.f_hz[j] > 2000.0 || r.response.coherence[j] < min_coherence) continue;
    const C t = ns::twin_linear_response(ns::twin_params(c.sim), c.payload, r.response.f_hz[j]);
    o.db = std::max(o.db, std::abs(db(r.response.h[j] / t)));
    o.deg = std::max(o.deg, std::abs(deg(r.response.h[j] / t)));
    ++o.lines;
  }
  return o;
}

void report(const char* what, const ns::IdentResult& r, const Overlay& o) {
  const auto& f = r.fit;
  std::printf("%-9s %5.1f s, %3zu lines (%3d compared), against the twin: %.3f dB %.2f deg; b0 %+.3f%% a1 %+.2f%% a0 %+.3f%% "
              "f0 %+.3f%% (sigma %.2g%%), %zu higher modes, rms %.3f dB %.2f deg\n",
              what, r.excitation.duration_s(), r.response.f_hz.size(), o.lines, o.db, o.deg, 100 * (f.b0.value / r.truth.b0 - 1),
              100 * (f.a1.value / r.truth.a1 - 1), 100 * (f.a0.value / r.truth.a0 - 1), 100 * (f.f0_hz.value / r.truth.f0_hz() - 1),
              100 * f.f0_hz.sigma / f.f0_hz.value, f.modes.size(), f.rms_db, f.rms_deg);
}

void expect_table1(const ns::IdentResult& r, const char* what) {
  const auto& f = r.fit;
  EXPECT_NEAR(f.b0.value / r.truth.b0, 1.0, 0.02) << what;
  EXPECT_NEAR(f.a0.value / r.truth.a0, 1.0, 0.02) << what;
  EXPECT_NEAR(f.f0_hz.value / r.truth.f0_hz(), 1.0, 0.005) << what;
  // The uncertainty is honest: the truth within 4 sigma of b0 / a0 and f0 (s^2 holds the mismatch).
  EXPECT_LT(std::abs(f.f0_hz.value - r.truth.f0_hz()), 4.0 * f.f0_hz.sigma + 1e-3 * r.truth.f0_hz()) << what;
  EXPECT_GT(f.b0.sigma, 0.0) << what;
}

}  // namespace

TEST(Twin, OpenLoopMeasurementsOverlayTheTwinsLinearModelAndRecoverTableI) {
  for (auto kind : kKinds) {
    ns::IdentConfig c;
    c.excitation = twin_spec(kind);
    const ns::IdentResult r = ns::identify(c);
    // Multisine, PRBS and stepped sine put their power on few lines or on one at a time: every
    // line is compared. Noise and chirp spread theirs over every bin: at 2 kHz (the stage 60 dB
    // below its static gain) their lines are noisy in this time, and those with gamma^2 < 0.95
    // are left out (docs/ident.md).
    const bool broadband = kind == ni::ExcitationKind::kNoise || kind == ni::ExcitationKind::kChirp;
    const Overlay o = overlay(c, r, broadband ? 0.95 : 0.0);
    report(ni::to_string(kind), r, o);
    EXPECT_GT(o.lines, broadband ? 300 : 35) << ni::to_string(kind);
    EXPECT_LT(o.db, 1.0) << ni::to_string(kind);
    EXPECT_LT(o.deg, 5.0) << ni::to_string(kind);
    expect_table1(r, ni::to_string(kind));
  }
}

TEST(Twin, WithThePayloadTheFitFindsCase1) {
  ns::IdentConfig c;
  c.excitation = twin_spec(ni::ExcitationKind::kMultisine);
  c.payload = true;
  const ns::IdentResult r = ns::identify(c);
  report("payload", r, overlay(c, r, 0.0));
  EXPECT_EQ(r.truth, nanomrac::control::table1::kWithPayload);
  expect_table1(r, "payload");
}

TEST(Twin, ClosedLoopMeasurementsFindThePlantThroughTheFeedback) {
  for (auto kind : {ni::ExcitationKind::kMultisine, ni::ExcitationKind::kPrbs, ni::ExcitationKind::kNoise}) {
    ns::IdentConfig c;
    c.excitation = twin_spec(kind);
    c.excitation.periods = kind == ni::ExcitationKind::kNoise ? 48 : 24;  // within a reference table's 262144 samples
    c.excitation.amplitude = 0.1;  // um of the reference: about 1 V at the amplifier, as above
    c.closed_loop = true;
    const ns::IdentResult r = ns::identify(c);
    const Overlay o = overlay(c, r, 0.95);  // the feedback leaves the plant's input small above its bandwidth
    report((std::string("closed ") + ni::to_string(kind)).c_str(), r, o);
    EXPECT_GT(o.lines, 30) << ni::to_string(kind);
    EXPECT_LT(o.db, 1.0) << ni::to_string(kind);
    EXPECT_LT(o.deg, 5.0) << ni::to_string(kind);
    expect_table1(r, ni::to_string(kind));
  }
}

TEST(Twin, TheGuardEndsAnOpenLoopRunThatLeavesItsBounds) {
  ns::IdentConfig c;
  c.excitation = twin_spec(ni::ExcitationKind::kMultisine);
  c.excitation.offset = 600.0;  // V: over the DAC's +-200 V (at the amplifier's output)
  try {
    ns::identify(c);
    FAIL() << "no trip";
  } catch (const std::runtime_error& e) {
    EXPECT_NE(std::string(e.what()).find("guard: DAC saturated for 100"), std::string::npos) << e.what();
  }
  c.excitation.offset = 100.0;  // V: about 10.6 um
  c.sim.guard.max_position_um = 5.0;
  try {
    ns::identify(c);
    FAIL() << "no trip";
  } catch (const std::runtime_error& e) {
    EXPECT_NE(std::string(e.what()).find("guard: position |y| = 5."), std::string::npos) << e.what();
  }
}

// Fig. 4: the low-frequency gain against the amplitude of a 10 Hz sine. The twin's play
// operators give the describing gain G(A) (twin/hysteresis.hpp): the sweep must follow it.
TEST(Twin, TheGainSweepFollowsTheHysteresisDescribingGain) {
  ns::IdentConfig c;
  const std::vector<double> a{0.1, 0.3, 1.0, 3.0, 10.0, 30.0, 100.0};
  // The default sensor spans +-10 um: 100 V (about 20 um) clips it, and the sweep says so.
  try {
    ns::gain_sweep(c, a);
    FAIL() << "no clipping reported";
  } catch (const std::runtime_error& e) {
    EXPECT_NE(std::string(e.what()).find("at 100 V: the ADC clipped"), std::string::npos) << e.what();
  }
  c.sim.twin.sensor_gain_v_per_um = 0.4;  // +-25 um
  const auto sweep = ns::gain_sweep(c, a);
  const nanomrac::twin::PiezoHysteresis h(ns::twin_params(c.sim).hysteresis, 1.0 / 40000.0);
  for (const auto& p : sweep) {
    const double expected = h.describing_gain(p.amplitude_v) / h.describing_gain(a.front()) - 1.0;
    std::printf("A = %6.1f V: gain %.5f um/V, change %+.1f%% (describing gain %+.1f%%), coherence %.5f\n", p.amplitude_v,
                p.gain_um_per_v, 100 * p.relative_change, 100 * expected, p.coherence);
    EXPECT_NEAR(p.relative_change, expected, 0.05 * (1.0 + expected)) << p.amplitude_v;
  }
  EXPECT_GT(sweep.back().relative_change, 0.9) << "the paper: over 90 % at 100 V against 100 mV";
  for (std::size_t i = 1; i < sweep.size(); ++i) EXPECT_GE(sweep[i].relative_change, sweep[i - 1].relative_change);
}
