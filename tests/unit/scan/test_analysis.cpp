// The twin's sample surface (common/twin/surface.hpp) against its definition, and the grating
// pitch measured from an image of it (common/scan/analysis.hpp) against the pitch it was made with.
#include <cmath>
#include <cstdio>
#include <stdexcept>
#include <string>

#include <gtest/gtest.h>

#include "scan/analysis.hpp"
#include "twin/surface.hpp"

namespace nanomrac {
namespace {

using twin::Surface;
using twin::SurfaceParams;

TEST(Surface, TheGratingTheTiltAndTheEdgesAreWhereTheyAreDefined) {
  SurfaceParams p;
  p.noise_nm = 0.0;
  const Surface s(p);
  EXPECT_EQ(s.height(0.25, 3.0), 0.02);  // on a line
  EXPECT_EQ(s.height(0.75, 3.0), 0.0);   // between two
  EXPECT_EQ(s.height(3.25, -1.0), 0.02);
  EXPECT_EQ(s.height(-0.75, 0.0), 0.02);  // periodic on both sides of the origin
  p.tilt_x = 0.01;
  p.tilt_y = -0.002;
  p.offset_um = 0.1;
  p.edge_um = 0.1;
  const Surface t(p);
  EXPECT_DOUBLE_EQ(t.height(0.75, 2.0), 0.1 + 0.0075 - 0.004);
  EXPECT_DOUBLE_EQ(t.height(0.05, 0.0), 0.1 + 0.0005 + 0.01);  // half-way up the rising edge
  EXPECT_DOUBLE_EQ(t.height(0.55, 0.0), 0.1 + 0.0055 + 0.01);  // half-way down the falling edge
  p = SurfaceParams{};
  p.kind = SurfaceParams::Kind::kGrid;
  p.noise_nm = 0.0;
  const Surface g(p);
  EXPECT_EQ(g.height(0.25, 0.25), 0.02);
  EXPECT_EQ(g.height(0.25, 0.75), 0.0);
  EXPECT_EQ(g.height(0.75, 0.25), 0.0);
}

TEST(Surface, TheHeightChannelHasItsNoiseAndItsAdcAndIsSeeded) {
  SurfaceParams p;
  p.noise_nm = 0.5;
  Surface a(p), b(p);
  const int n = 40000;
  double sum = 0, sum2 = 0;
  const double lsb = 2.0 * p.adc_range_um / 65536.0;
  for (int i = 0; i < n; ++i) {
    const double z = a.read(0.25, 0.0);
    EXPECT_EQ(z, b.read(0.25, 0.0));
    EXPECT_NEAR(std::remainder(z, lsb), 0.0, 1e-15) << "on the ADC's grid";
    sum += z - 0.02;
    sum2 += (z - 0.02) * (z - 0.02);
  }
  const double mean = sum / n, rms = std::sqrt(sum2 / n - mean * mean);
  EXPECT_NEAR(mean, 0.0, 2e-5);
  EXPECT_NEAR(rms * 1e3, std::sqrt(0.5 * 0.5 + lsb * 1e3 * lsb * 1e3 / 12.0), 0.02);  // noise and quantisation
}

TEST(Surface, BadParametersAreNamed) {
  SurfaceParams p;
  p.duty = 1.2;
  try {
    Surface s(p);
    FAIL();
  } catch (const std::invalid_argument& e) {
    EXPECT_NE(std::string(e.what()).find("surface.duty = 1.2 is out of range (0, 1)"), std::string::npos) << e.what();
  }
  p.duty = 0.5;
  p.edge_um = 0.6;
  EXPECT_THROW(Surface{p}, std::invalid_argument);
  EXPECT_THROW(twin::parse_surface_kind("checkerboard"), std::invalid_argument);
}

// An image of the grating as a scan at the pixel centres would give it (tilted, noisy, on the
// ADC's grid): the pitch measured within 0.3 % of the grating's, for two gratings.
TEST(GratingPitch, MeasuredFromAnImageWithinAFractionOfAPercent) {
  for (const double pitch : {1.0, 0.7}) {
    SCOPED_TRACE(pitch);
    SurfaceParams p;
    p.pitch_um = pitch;
    p.x0_um = 0.13;
    p.tilt_x = 0.01;
    p.tilt_y = 0.004;
    p.noise_nm = 0.3;
    p.edge_um = pitch == 0.7 ? 0.05 : 0.0;
    Surface s(p);
    scan::Image im;
    im.pixels = 256;
    im.lines = 16;
    im.v.resize(256 * 16);
    const double x0 = -2.84, w = 5.68 / 256, y0 = -3.0, dy = 6.0 / 16;
    for (int r = 0; r < 16; ++r)
      for (int q = 0; q < 256; ++q) im.at(r, q) = s.read(x0 + (q + 0.5) * w, y0 + (r + 0.5) * dy);
    const scan::PitchResult m = scan::grating_pitch(im, x0, w);
    EXPECT_EQ(m.rows, 16);
    EXPECT_GE(m.edges, 16 * 4);
    EXPECT_NEAR(m.pitch_um, pitch, 0.003 * pitch);
    std::printf("[test] grating %.2f um: measured %.5f um from %d edges in %d rows\n", pitch, m.pitch_um, m.edges, m.rows);
  }
  scan::Image flat;
  flat.pixels = 64;
  flat.lines = 2;
  flat.v.assign(128, 0.0);
  EXPECT_TRUE(std::isnan(scan::grating_pitch(flat, 0.0, 0.1).pitch_um));
}

}  // namespace
}  // namespace nanomrac
