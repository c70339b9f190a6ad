#pragma once
// The design plant of the paper's Section II (units: um, V, s).
//
//   Gm(s) = b0 / (s^2 + a1 s + a0)                          eq. (1), the stage
//   Wa(s) = Wr(s) = wc^2 / (s^2 + sqrt(2) wc s + wc^2)      eq. (2), AA and reconstruction
//   Gp(s) = (1/s) Wa(s) Gm(s) Wr(s) = kp / Rp(s)            eq. (3), order n_p = 7
//   kp = b0 wc^4,  Rp(s) = s (s^2 + sqrt(2) wc s + wc^2)^2 (s^2 + a1 s + a0)
//
// The integrator is the controller's (Fig. 6: the law's u drives it and its output is
// the DAC voltage); it is part of Gp for the design. Pure, configure time.

#include <string>

#include "control/polynomial.hpp"
#include "control/state_space.hpp"
#include "control/transfer_function.hpp"

namespace nanomrac::control {

/// theta_p = [b0, a1, a0]: b0 in um/(s^2 V), a1 in 1/s, a0 in 1/s^2.
struct PlantParameters {
  double b0 = 0.0;
  double a1 = 0.0;
  double a0 = 0.0;

  /// Low-frequency gain b0/a0 (um/V).
  [[nodiscard]] double dc_gain() const { return b0 / a0; }
  /// Natural frequency f0 = sqrt(a0) / 2 pi (Hz).
  [[nodiscard]] double f0_hz() const;
  /// Damping ratio zeta = a1 / (2 sqrt(a0)).
  [[nodiscard]] double zeta() const;
  friend bool operator==(const PlantParameters&, const PlantParameters&) = default;
};

/// Table I of the paper (identified from frequency responses).
namespace table1 {
/// Case 1): 15.7 g payload on the sample platform. The design's default.
inline constexpr PlantParameters kWithPayload{1.97e6, 127.0, 18.1e6};
/// Case 2): no payload.
inline constexpr PlantParameters kWithoutPayload{2.33e6, 131.0, 21.9e6};
}  // namespace table1

/// Throws std::invalid_argument naming the first bad value (b0, a1, a0 must be finite and > 0).
void validate(const PlantParameters& p);

/// Gm(s) of eq. (1), scaled at omega_n.
TransferFunction stage_tf(const PlantParameters& p, double omega_n);
/// Wa(s) = Wr(s) of eq. (2).
TransferFunction filter_tf(double omega_c, double omega_n);
/// kp = b0 wc^4 (um V^-1 s^-5... i.e. such that Gp = kp / Rp).
double design_plant_gain(const PlantParameters& p, double omega_c);
/// Rp(s) in the scaled variable s_bar = s / omega_n, normalised to be monic.
Polynomial design_plant_den_scaled(const PlantParameters& p, double omega_c, double omega_n);
/// Gp(s) of eq. (3).
TransferFunction design_plant_tf(const PlantParameters& p, double omega_c, double omega_n);
/// Gp as the physical chain integrator -> Wr -> Gm -> Wa, each section with scaled
/// states; the input is the law's u (V/s), the output y (um). States: [u_dac, Wr(2), Gm(2), Wa(2)].
StateSpace design_plant_ss(const PlantParameters& p, double omega_c);

}  // namespace nanomrac::control
