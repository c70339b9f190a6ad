// The twin of a stage of several axes (common/twin/stage.hpp): an uncoupled axis is the twin of
// one axis bit for bit; the coupling moves the other axis by c um per um, seen by its sensor and
// at the probe; the height channel reads the surface where the probe is.
#include "twin/stage.hpp"

#include <cmath>
#include <stdexcept>
#include <string>

#include <gtest/gtest.h>

namespace nanomrac::twin {
namespace {

TEST(Stage, AnUncoupledAxisIsTheTwinOfOneAxisBitForBit) {
  StageParams p = two_axis_stage();
  p.coupling = {};
  StageTwin st(p);
  DigitalTwin lone(p.axis[0]);
  double y[2], u[2];
  for (int k = 0; k < 20000; ++k) {
    st.read_adc(y);
    const double yl = lone.read_adc();
    ASSERT_EQ(y[0], yl) << "sample " << k;
    u[0] = 20.0 * std::sin(2.0 * M_PI * 50.0 * k / 40000.0);
    u[1] = 10.0 * std::sin(2.0 * M_PI * 7.0 * k / 40000.0);
    st.write_dac(u);
    lone.write_dac(u[0]);
  }
}

// Ideal twins (no noise, no ADC) at rest under constant voltages: axis y reads c_yx times x's
// displacement, and the probe is there; x is coupled to y's own motion only (none here), not to
// the motion x itself caused in y.
TEST(Stage, TheFastAxisMovesTheSlowOneByItsCoupling) {
  StageParams p = two_axis_stage();
  p.surface.reset();
  for (int a = 0; a < 2; ++a) p.axis[a].mode = TwinParams::Mode::kIdeal;
  StageTwin st(p);
  DigitalTwin lone(p.axis[0]);
  const double u[2] = {20.0, 0.0};
  double y[2];
  for (int k = 0; k < 40000; ++k) {  // 1 s: every transient long gone
    st.read_adc(y);
    st.write_dac(u);
    lone.write_dac(u[0]);
  }
  st.read_adc(y);
  const double x = st.axis(0).true_position(), x_alone = lone.true_position();
  EXPECT_NEAR(x_alone, 20.0 * p.axis[0].before.b0 / p.axis[0].before.a0, 1e-9);  // the DC gain b0/a0
  EXPECT_NEAR(y[1], 0.01 * x, 1e-9 * std::abs(x));                            // y's sensor sees c_yx x
  EXPECT_NEAR(st.probe_position(1), 0.01 * x, 1e-9 * std::abs(x));
  EXPECT_EQ(st.axis(1).true_position(), 0.0);  // y's own stage did not move
  EXPECT_NEAR(y[0], x_alone, 1e-9 * std::abs(x));
}

// A stage of three axes (the configuration's stage.axes 3), ideal twins at rest under constant
// voltages on x and z: y reads c_yx x + c_yz z, z reads its own displacement and c_zx x; z's
// default plant is the paper's (Table I), with its own noise seed.
TEST(Stage, AThirdAxisIsCoupledByItsOwnCoefficients) {
  StageParams p = two_axis_stage();
  EXPECT_EQ(p.axes, 2);
  EXPECT_EQ(p.axis[2].before.b0, TwinParams{}.before.b0);
  EXPECT_NE(p.axis[2].seed, p.axis[0].seed);
  EXPECT_NE(p.axis[2].seed, p.axis[1].seed);
  p.axes = 3;
  p.surface.reset();
  p.coupling[2][0] = 0.03;   // x -> z
  p.coupling[1][2] = -0.02;  // z -> y
  for (int a = 0; a < 3; ++a) p.axis[a].mode = TwinParams::Mode::kIdeal;
  StageTwin st(p);
  EXPECT_EQ(st.axes(), 3);
  const double u[3] = {20.0, 0.0, 10.0};
  double y[3];
  for (int k = 0; k < 40000; ++k) {
    st.read_adc(y);
    st.write_dac(u);
  }
  st.read_adc(y);
  const double x = st.axis(0).true_position(), z = st.axis(2).true_position();
  EXPECT_NEAR(z, 10.0 * p.axis[2].before.b0 / p.axis[2].before.a0, 1e-9);  // z's own DC gain
  EXPECT_NEAR(y[1], 0.01 * x - 0.02 * z, 1e-9 * std::abs(x));
  EXPECT_NEAR(y[2], z + 0.03 * x, 1e-9 * std::abs(z));
  EXPECT_NEAR(st.probe_position(2), z + 0.03 * x, 1e-9 * std::abs(z));
  EXPECT_NEAR(y[0], x + 0.005 * st.axis(1).true_position(), 1e-9 * std::abs(x));
}

TEST(Stage, TheHeightChannelReadsTheSurfaceWhereTheProbeIs) {
  StageParams p = two_axis_stage();
  SurfaceParams s = *p.surface;
  StageTwin st(p);
  Surface ref(s);
  double y[2];
  for (int k = 0; k < 4000; ++k) {
    const double u[2] = {30.0 * std::sin(2.0 * M_PI * 50.0 * k / 40000.0), 15.0};
    st.read_adc(y);
    const double h = st.read_height();
    ASSERT_EQ(h, ref.read(st.probe_position(0), st.probe_position(1))) << "sample " << k;
    st.write_dac(u);
  }
}

TEST(Stage, TheSlowAxisIsSlowerAndBadCouplingIsNamed) {
  const StageParams p = two_axis_stage();
  const auto& x = p.axis[0].before;
  const auto& y = p.axis[1].before;
  EXPECT_DOUBLE_EQ(std::sqrt(y.a0), std::sqrt(x.a0) / 2.0);                                  // half the resonance
  EXPECT_DOUBLE_EQ(y.b0 / y.a0, x.b0 / x.a0);                                                // the same DC gain
  EXPECT_DOUBLE_EQ(y.a1 / (2.0 * std::sqrt(y.a0)), x.a1 / (2.0 * std::sqrt(x.a0)));          // the same damping
  StageParams bad = p;
  bad.coupling[1][0] = 0.5;
  try {
    StageTwin t(bad);
    FAIL();
  } catch (const std::invalid_argument& e) {
    EXPECT_NE(std::string(e.what()).find("coupling[1][0] = 0.5"), std::string::npos) << e.what();
  }
  bad = p;
  bad.coupling[0][0] = 0.1;
  EXPECT_THROW(StageTwin{bad}, std::invalid_argument);
}

}  // namespace
}  // namespace nanomrac::twin
