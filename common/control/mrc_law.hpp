#pragma once
// The MRC control law of Fig. 6 as a real-time object (Section III-B):
//
//   u     = theta1^T (alpha/Lambda) u + theta2^T (alpha/Lambda) y + theta3 y + c0 r
//   u_dac = integral of u        (the integrator of eq. (3), the controller's own)
//
// The two filter banks (alpha/Lambda) u and (alpha/Lambda) y are realised in the scaled
// states z_k = omega_n^(6-k) w^(k), Lambda w = input, so that the state is O(input) and the
// matrices are O(omega_n) at any tuning. The filter states do not depend on theta_c, so a
// parameter change never disturbs them.
//
// Parameters apart from state: `OutputFilter` (Lambda, fixed for the life of the law),
// `ScaledTheta` (theta_c, immutable, swapped as one pointer at a sample boundary), and
// `MrcState` (the 13 states). step() integrates the continuous law over one sample with
// Bogacki–Shampine RK3 (as in the paper), r and y held constant over the sample.
//
// RT contract: step(), set_theta(), derivative() and output() never allocate, lock,
// throw or log (tested by counting allocations).

#include <array>
#include <limits>

#include <Eigen/Core>

#include "control/bs3.hpp"
#include "control/mrc_design.hpp"

namespace nanomrac::control {

inline constexpr int kMrcStates = 2 * kThetaSize + 1;
using MrcState = Eigen::Matrix<double, kMrcStates, 1>;  // [z_u(6), z_y(6), u_dac]

/// 1/Lambda in the scaled variable: companion matrix of Lambda_bar, omega_n.
struct OutputFilter {
  std::array<double, kThetaSize> lambda_bar{};  // ascending coefficients 0..5 (monic, 6th implied)
  double omega_n = 1.0;
  static OutputFilter from_spec(const DesignSpec& spec);  // configure time
};

class MrcLaw {
 public:
  /// h = 1 / fs (s). `theta` must outlive its use by the law (the caller owns the
  /// parameter objects; see set_theta).
  MrcLaw(const OutputFilter& filter, double h, const ScaledTheta* theta);

  /// Consumes r_k and y_k (um), integrates the law over [t_k, t_k + h] and returns the
  /// DAC voltage u_dac(t_k + h) (V), to be written now and held for one period.
  double step(double r, double y) noexcept;

  /// Swaps theta_c at a sample boundary (one pointer store; non-null).
  void set_theta(const ScaledTheta* theta) noexcept { theta_ = theta; }
  [[nodiscard]] const ScaledTheta* theta() const noexcept { return theta_; }

  /// The continuous-time law: dx = f(x, r, y). Exposed so that a test or a simulator can
  /// integrate the law jointly with a continuous plant.
  void derivative(const MrcState& x, double r, double y, MrcState& dx) const noexcept;
  /// The law's u (V/s, the integrator input) at state x.
  [[nodiscard]] double u(const MrcState& x, double r, double y) const noexcept;

  /// DAC limits on u_dac (V): the value step() returns is always clamped to them, as the
  /// DAC would. Without anti-windup the integrator state runs on past the limit (the
  /// paper's law, which winds up); with anti-windup (the paper's future work) it stops at
  /// the limit while u pushes outward, and the u filter bank then sees u = 0, the input
  /// the plant actually got (conditional integration). Default: no limits.
  void set_output_limits(double lo, double hi, bool anti_windup) noexcept {
    lo_ = lo;
    hi_ = hi;
    anti_windup_ = anti_windup;
  }
  [[nodiscard]] bool at_limit() const noexcept { return x_[kMrcStates - 1] <= lo_ || x_[kMrcStates - 1] >= hi_; }

  /// The DAC value (clamped integrator state).
  [[nodiscard]] double output() const noexcept;
  [[nodiscard]] const MrcState& state() const noexcept { return x_; }
  void set_state(const MrcState& x) noexcept { x_ = x; }
  void reset() noexcept { x_.setZero(); }
  [[nodiscard]] double h() const noexcept { return h_; }

 private:
  OutputFilter filter_;
  double h_;
  const ScaledTheta* theta_;
  MrcState x_ = MrcState::Zero();
  double lo_ = -std::numeric_limits<double>::infinity();
  double hi_ = std::numeric_limits<double>::infinity();
  bool anti_windup_ = false;
  Bs3<MrcState> bs3_{MrcState::Zero()};
};

}  // namespace nanomrac::control
