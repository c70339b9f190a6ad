#include "twin/surface.hpp"

#include <cmath>
#include <stdexcept>

#include "control/mrc_design.hpp"
#include "twin/twin.hpp"

namespace nanomrac::twin {

namespace {

std::string num(double x) { return control::format_number(x); }

}  // namespace

const char* to_string(SurfaceParams::Kind k) noexcept {
  return k == SurfaceParams::Kind::kFlat ? "flat" : k == SurfaceParams::Kind::kGrid ? "grid" : "lines";
}

SurfaceParams::Kind parse_surface_kind(const std::string& s) {
  if (s == "flat") return SurfaceParams::Kind::kFlat;
  if (s == "lines") return SurfaceParams::Kind::kLines;
  if (s == "grid") return SurfaceParams::Kind::kGrid;
  throw std::invalid_argument("surface.kind = '" + s + "' is unknown (allowed: flat, lines, grid)");
}

void validate(const SurfaceParams& p) {
  auto fin = [](double v, const char* what) {
    if (!std::isfinite(v)) throw std::invalid_argument(std::string("surface.") + what + " = " + num(v) + " is not a finite number");
  };
  for (const auto& [v, n] : {std::pair{p.pitch_um, "pitch_um"}, {p.step_um, "step_um"}, {p.duty, "duty"},
                             {p.edge_um, "edge_um"}, {p.x0_um, "x0_um"}, {p.y0_um, "y0_um"}, {p.tilt_x, "tilt_x"},
                             {p.tilt_y, "tilt_y"}, {p.offset_um, "offset_um"}, {p.noise_nm, "noise_nm"},
                             {p.adc_range_um, "adc_range_um"}})
    fin(v, n);
  if (!(p.pitch_um > 0.0)) throw std::invalid_argument("surface.pitch_um = " + num(p.pitch_um) + " must be > 0");
  if (!(p.duty > 0.0 && p.duty < 1.0)) throw std::invalid_argument("surface.duty = " + num(p.duty) + " is out of range (0, 1)");
  if (!(p.edge_um >= 0.0 && p.edge_um < p.duty * p.pitch_um && p.edge_um < (1.0 - p.duty) * p.pitch_um))
    throw std::invalid_argument("surface.edge_um = " + num(p.edge_um) + " is out of range [0, " +
                                num(std::min(p.duty, 1.0 - p.duty) * p.pitch_um) + ") (the narrower part of a period)");
  if (p.noise_nm < 0.0) throw std::invalid_argument("surface.noise_nm = " + num(p.noise_nm) + " must be >= 0");
  if (p.adc_bits < 8 || p.adc_bits > 24)
    throw std::invalid_argument("surface.adc_bits = " + std::to_string(p.adc_bits) + " is out of range [8, 24]");
  if (!(p.adc_range_um > 0.0)) throw std::invalid_argument("surface.adc_range_um = " + num(p.adc_range_um) + " must be > 0");
}

Surface::Surface(const SurfaceParams& p) : p_(p), rng_(p.seed) { validate(p); }

double Surface::profile(double u) const noexcept {
  const double P = p_.pitch_um, s = u - std::floor(u / P) * P, up = p_.duty * P, e = p_.edge_um;
  if (e <= 0.0) return s < up ? 1.0 : 0.0;
  if (s < e) return s / e;                      // the rising edge
  if (s < up) return 1.0;                       // the raised part
  if (s < up + e) return 1.0 - (s - up) / e;    // the falling edge
  return 0.0;
}

double Surface::height(double x, double y) const noexcept {
  double g = 0.0;
  if (p_.kind == SurfaceParams::Kind::kLines) g = profile(x - p_.x0_um);
  if (p_.kind == SurfaceParams::Kind::kGrid) g = profile(x - p_.x0_um) * profile(y - p_.y0_um);
  return p_.offset_um + p_.tilt_x * x + p_.tilt_y * y + p_.step_um * g;
}

double Surface::read(double x, double y) noexcept {
  const double z = height(x, y) + (p_.noise_nm > 0.0 ? 1e-3 * p_.noise_nm * normal_(rng_) : 0.0);
  return DigitalTwin::quantise(z, p_.adc_range_um, p_.adc_bits);
}

}  // namespace nanomrac::twin
