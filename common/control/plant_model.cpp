#include "control/plant_model.hpp"

#include <cstdio>

#include <cmath>
#include <numbers>
#include <stdexcept>

namespace nanomrac::control {

double PlantParameters::f0_hz() const { return std::sqrt(a0) / (2.0 * std::numbers::pi); }
double PlantParameters::zeta() const { return a1 / (2.0 * std::sqrt(a0)); }

void validate(const PlantParameters& p) {
  // A piezo stage of this kind: Table I is b0 ~ 2e6, a1 ~ 130, a0 ~ 2e7; the bounds leave
  // orders of magnitude (a resonance up to 50 kHz, damping up to zeta ~ 1.6 there).
  auto check = [](const char* name, const char* unit, double v, double hi) {
    if (!std::isfinite(v) || !(v > 0.0) || !(v <= hi)) {
      char buf[160];
      std::snprintf(buf, sizeof buf, "%s = %.6g %s is out of range (0, %.6g]", name, v, unit, hi);
      throw std::invalid_argument(buf);
    }
  };
  check("b0", "um/(s^2 V)", p.b0, 1e12);
  check("a1", "1/s", p.a1, 1e6);
  check("a0", "1/s^2", p.a0, 1e11);
}

TransferFunction stage_tf(const PlantParameters& p, double omega_n) {
  return TransferFunction::from_raw(Polynomial{p.b0}, Polynomial{p.a0, p.a1, 1.0}, omega_n);
}

TransferFunction filter_tf(double omega_c, double omega_n) {
  const double wc = omega_c / omega_n;
  return TransferFunction(Polynomial{wc * wc}, Polynomial{wc * wc, std::numbers::sqrt2 * wc, 1.0}, omega_n);
}

double design_plant_gain(const PlantParameters& p, double omega_c) {
  return p.b0 * std::pow(omega_c, 4);
}

Polynomial design_plant_den_scaled(const PlantParameters& p, double omega_c, double omega_n) {
  const double wc = omega_c / omega_n;
  const Polynomial filt{wc * wc, std::numbers::sqrt2 * wc, 1.0};
  const Polynomial stage{p.a0 / (omega_n * omega_n), p.a1 / omega_n, 1.0};
  return Polynomial{0.0, 1.0} * filt * filt * stage;
}

TransferFunction design_plant_tf(const PlantParameters& p, double omega_c, double omega_n) {
  const double kp_bar = design_plant_gain(p, omega_c) / std::pow(omega_n, 7);
  return TransferFunction(Polynomial{kp_bar}, design_plant_den_scaled(p, omega_c, omega_n), omega_n);
}

StateSpace design_plant_ss(const PlantParameters& p, double omega_c) {
  const double wc2 = omega_c * omega_c;
  const StateSpace filt = realize_second_order(wc2, std::numbers::sqrt2 * omega_c, wc2);
  const StateSpace stage = realize_second_order(p.b0, p.a1, p.a0);
  return series(series(series(integrator(), filt), stage), filt);
}

}  // namespace nanomrac::control
