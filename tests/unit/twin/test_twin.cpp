#include <algorithm>
#include <cmath>
#include <cstring>

#include <gtest/gtest.h>

#include "support/alloc_counter.hpp"
#include "support/twin_gain.hpp"
#include "twin/hysteresis.hpp"
#include "twin/twin.hpp"

namespace nt = nanomrac::twin;
namespace nc = nanomrac::control;

namespace {
// The calibration measurement of docs/validation.md (tests/support/twin_gain.hpp).
double measured_gain(double amplitude_v, bool hysteresis = true) {
  nt::TwinParams p = nanomrac::testing::quiet_twin();
  if (!hysteresis) p.hysteresis.plays = p.hysteresis.creep_terms = 0;
  return nanomrac::testing::measured_gain(p, amplitude_v);
}
}  // namespace

TEST(Hysteresis, PlayOperatorClosedForm) {
  nt::HysteresisParams hp;
  hp.plays = 1;
  hp.r_max_v = 20.0;  // one play, r = 10 V
  hp.density = 0.1;   // w = 2
  hp.creep_terms = 0;
  nt::PiezoHysteresis h(hp, 1e-4);
  double lo = 1e300, hi = -1e300, at_zero_up = 0, at_zero_down = 0;
  double prev = 0.0;
  for (int k = 0; k < 4000; ++k) {
    const double u = 30.0 * std::sin(2 * M_PI * k / 1000.0);
    const double d = h.update(u);
    if (k >= 2000) {
      lo = std::min(lo, d);
      hi = std::max(hi, d);
      if (prev < 0.0 && u >= 0.0) at_zero_up = d;
      if (prev > 0.0 && u <= 0.0) at_zero_down = d;
    }
    prev = u;
  }
  EXPECT_NEAR(hi - lo, 2.0 * 2.0 * (30.0 - 10.0), 1e-9);            // w * 2 (A - r)
  EXPECT_NEAR(at_zero_down - at_zero_up, 2.0 * 2.0 * 10.0, 1.0);     // loop width at u = 0: w * 2 r (to one input step)
  EXPECT_NEAR(h.describing_gain(30.0), 1.0 + 2.0 * (1.0 - 10.0 / 30.0), 1e-12);
}

TEST(Twin, GainVersusAmplitudeMatchesTheCalibration) {
  // Calibration targets (docs/validation.md): G(0.1 V) = 1 (small signal), G rising with
  // amplitude, over 1.9 at 100 V (Fig. 4: "over 90 %"), and about 1.2 / 1.34 at the
  // piezo amplitudes of the 3 um / 6 um experiments (Table III: b0/a0 = 0.130 / 0.144
  // against 0.109). Tolerance 3 % against the play operators' closed form.
  const nt::PiezoHysteresis h(nt::HysteresisParams{}, 1.0 / 40000.0);
  double prev = 0.0;
  for (double a : {0.1, 1.0, 10.0, 23.0, 37.0, 60.0, 100.0}) {
    const double g = measured_gain(a);
    EXPECT_NEAR(g / h.describing_gain(a), 1.0, 0.03) << a << " V";
    EXPECT_GE(g, prev - 1e-3) << a;
    prev = g;
  }
  EXPECT_NEAR(measured_gain(0.1), 1.0, 0.03);
  EXPECT_GT(measured_gain(100.0), 1.9);
  EXPECT_NEAR(h.describing_gain(23.0), 1.2, 0.03);
  EXPECT_NEAR(h.describing_gain(37.0), 1.34, 0.03);
  EXPECT_NEAR(measured_gain(50.0, false), 1.0, 0.03);  // without hysteresis: the linear stage
}

TEST(Twin, IdealModeIsTheLinearModel) {
  nt::TwinParams p;
  p.mode = nt::TwinParams::Mode::kIdeal;
  nt::DigitalTwin twin(p);
  // DC: u = 10 V held -> y = 10 b0/a0 (Wa, Wr unity DC gain), no quantisation.
  for (int k = 0; k < 40000; ++k) {
    (void)twin.read_adc();
    twin.write_dac(10.0);
  }
  EXPECT_NEAR(twin.read_adc(), 10.0 * p.before.dc_gain(), 1e-9);
}

TEST(Twin, QuantiserIsSixteenBitsOnTenVolts) {
  const double lsb = 20.0 / 65536.0;
  EXPECT_DOUBLE_EQ(nt::DigitalTwin::quantise(0.4 * lsb, 10.0, 16), 0.0);
  EXPECT_DOUBLE_EQ(nt::DigitalTwin::quantise(0.6 * lsb, 10.0, 16), lsb);
  EXPECT_DOUBLE_EQ(nt::DigitalTwin::quantise(50.0, 10.0, 16), 10.0 - lsb);
  EXPECT_DOUBLE_EQ(nt::DigitalTwin::quantise(-50.0, 10.0, 16), -10.0);
}

// What the DAC holds for a written u (amplifier-output scale): a whole number of codes of
// 20 V / 2^16 at the DAC times the amplifier's gain, the nearest one, clamped to the range;
// exact in binary (the code times 25/4096); the ideal twin has no DAC.
TEST(Twin, TheDacHoldsTheNearestCodeWithinItsRange) {
  nt::TwinParams p;  // 16 bits over +-10 V, gain 20
  const double step = 20.0 / 65536.0 * 20.0;
  EXPECT_EQ(step, 25.0 / 4096.0);
  for (const double u : {0.0, 1e-4, 0.5 * step - 1e-9, 0.5 * step + 1e-9, 3.7, -12.345678, 199.99, -150.0}) {
    const double h = nt::dac_held(p, u);
    const double codes = h / step;
    EXPECT_EQ(codes, std::round(codes)) << u;
    EXPECT_LE(std::abs(h - u), 0.5 * step + 1e-12) << u;
  }
  EXPECT_EQ(nt::dac_held(p, 1000.0), (32768.0 - 1.0) * step);  // clamped at +10 V - 1 LSB
  EXPECT_EQ(nt::dac_held(p, -1000.0), -200.0);                  // and at -10 V
  p.mode = nt::TwinParams::Mode::kIdeal;
  EXPECT_EQ(nt::dac_held(p, 3.14159), 3.14159);
}

TEST(Twin, SameSeedSameRunBitForBit) {
  auto run = [](std::uint64_t seed) {
    nt::TwinParams p;
    p.seed = seed;
    p.change_time_s = 0.05;
    nt::DigitalTwin twin(p);
    std::vector<double> ys;
    for (int k = 0; k < 4000; ++k) {
      ys.push_back(twin.read_adc());
      twin.write_dac(20.0 * std::sin(k * 0.01));
    }
    return ys;
  };
  const auto a = run(42), b = run(42), c = run(43);
  ASSERT_EQ(a.size(), b.size());
  EXPECT_EQ(0, std::memcmp(a.data(), b.data(), a.size() * sizeof(double)));
  EXPECT_NE(a, c);
}

TEST(Twin, PayloadChangeKeepsPositionAndVelocity) {
  nt::TwinParams p;
  p.mode = nt::TwinParams::Mode::kIdeal;
  p.change_time_s = 0.01;  // sample 400
  nt::DigitalTwin twin(p);
  std::vector<double> y;
  for (int k = 0; k < 800; ++k) {
    (void)twin.read_adc();
    twin.write_dac(10.0 * std::sin(2 * M_PI * 50.0 * k / 40000.0));
    y.push_back(twin.true_position());
  }
  EXPECT_TRUE(twin.payload());
  // Around the switch the acceleration may jump (b0, a0 change), the velocity may not:
  // the step-to-step change of the first difference stays of the size it has elsewhere.
  double typical = 0.0;
  for (int k = 300; k < 390; ++k) typical = std::max(typical, std::abs((y[k + 1] - y[k]) - (y[k] - y[k - 1])));
  const double jump = std::abs((y[400] - y[399]) - (y[399] - y[398]));
  EXPECT_LT(jump, 3.0 * typical);
  // And the switch itself leaves the state alone.
  const double before = twin.true_position();
  twin.set_payload(false);
  EXPECT_DOUBLE_EQ(twin.true_position(), before);
}

TEST(Twin, ReadAndWriteAllocateNothing) {
  nt::DigitalTwin twin(nt::TwinParams{});
  nanomrac::testing::ScopedAllocCount count;
  for (int k = 0; k < 10000; ++k) {
    (void)twin.read_adc();
    twin.write_dac(5.0 * std::sin(k * 1e-3));
  }
  EXPECT_EQ(count.count(), 0u);
}

TEST(Twin, BadParametersAreNamed) {
  nt::TwinParams p;
  p.amp_gain = 0.0;
  try {
    nt::DigitalTwin t(p);
    FAIL();
  } catch (const std::invalid_argument& e) {
    EXPECT_NE(std::string(e.what()).find("amplifier gain"), std::string::npos) << e.what();
  }
  p = {};
  p.hysteresis.plays = 1000;
  EXPECT_THROW(nt::DigitalTwin{p}, std::invalid_argument);
  p = {};
  p.fc_hz = 30000.0;
  EXPECT_THROW(nt::DigitalTwin{p}, std::invalid_argument);
}
