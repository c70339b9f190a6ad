#pragma once
// Piezo hysteresis and creep as the input disturbance d_h of the paper's eq. (1):
//   f = beta (u_a + d_h),  d_h = sum_i w_i P_{r_i}[u_a] + sum_j c_j C_j[u_a]
//
// - Prandtl–Ishlinskii: play operators P_r[u](t) = max(u - r, min(u + r, P_r(t-))),
//   rate independent. For a symmetric periodic input of amplitude A the peak-to-peak
//   ratio of u_a + sum w_i P_{r_i} is the describing gain
//     G(A) = 1 + sum_{r_i < A} w_i (1 - r_i / A),
//   which rises with amplitude as in Fig. 4 (calibration in docs/validation.md).
// - Creep: first-order creep operators c_j / (tau_j s + 1) on u_a (exact discretisation).
// RT contract: update() never allocates or throws.

#include <array>

namespace nanomrac::twin {

inline constexpr int kMaxPlays = 64;
inline constexpr int kMaxCreep = 8;

struct HysteresisParams {
  int plays = 32;            // number of play operators
  double r_max_v = 150.0;    // thresholds at (i + 1/2) r_max / plays (V, amplifier output)
  double density = 0.0184;   // weight per volt of threshold: G(A) ~ 1 + density A / 2
  int creep_terms = 3;
  std::array<double, kMaxCreep> creep_weight{0.01, 0.015, 0.02};
  std::array<double, kMaxCreep> creep_tau_s{0.02, 0.3, 3.0};
};
/// Throws std::invalid_argument naming the bad value.
void validate(const HysteresisParams& p);

class PiezoHysteresis {
 public:
  PiezoHysteresis(const HysteresisParams& p, double h);
  /// Advances the operators with the amplifier output u_a (V) sampled at the start of a
  /// period of length h and returns d_h for that period (V).
  double update(double u_a) noexcept;
  /// The describing gain G(A) of the play operators (closed form above).
  [[nodiscard]] double describing_gain(double amplitude_v) const noexcept;
  void reset() noexcept;

 private:
  int n_;
  std::array<double, kMaxPlays> r_{}, w_{}, state_{};
  int nc_;
  std::array<double, kMaxCreep> cw_{}, decay_{}, cstate_{};
};

}  // namespace nanomrac::twin
