#pragma once
// Normalised adaptive laws for z = theta^T phi (eq. 8), theta = [b0, a1, a0]
// (Section III-C; Ioannou & Sun, Robust Adaptive Control, ch. 4):
//
//   m^2 = 1 + alpha0 phi^T phi,  eps = (z - theta^T phi) / m^2
//   integral (eq. 9):  theta' = -Gamma (R theta + Q),  R' = -kappa R + phi phi^T / m^2,
//                      Q' = -kappa Q - z phi / m^2,   R(0) = 0, Q(0) = 0
//   gradient:          theta' = Gamma eps phi
//   least squares:     theta' = P eps phi,  P' = beta P - P phi phi^T P / m^2, P(0) = Gamma,
//                      the beta P term switched off while ||P||_F > p_max (bounded forgetting)
//
// Defaults are the paper's: kappa = 2, alpha0 = 0.001, Gamma = diag(5e6, 5e1, 5e7).
// The paper's future work, as options:
//  - projection onto the box [lo, hi] per parameter (theta'_i = 0 when it would leave the
//    box, and theta clamped after each step): the box projection is exact for diagonal
//    Gamma (integral, gradient) and a conservative componentwise one for least squares;
//  - dead zone: no adaptation over a sample whose normalised error |eps| m is below g0.
// Integrated with BS3 over each sample, phi and z interpolated linearly between samples.
// RT contract: step() never allocates, locks or throws.

#include <string>

#include <Eigen/Core>

#include "control/bs3.hpp"
#include "control/plant_model.hpp"

namespace nanomrac::estimation {

enum class LawKind { kIntegral, kGradient, kLeastSquares };
LawKind parse_law_kind(const std::string& name);  // integral | gradient | least-squares
const char* to_string(LawKind k) noexcept;

struct AdaptiveLawParams {
  LawKind kind = LawKind::kIntegral;
  double kappa = 2.0;
  double alpha0 = 0.001;
  Eigen::Vector3d gamma{5e6, 5e1, 5e7};  // diagonal of Gamma (and P(0))
  double ls_forgetting = 2.0;             // beta
  double ls_p_max = 1e12;                 // bound on ||P||_F for the forgetting term
  bool projection = false;
  // Physical bounds when projecting: b0, a0 > 0 with a decade of margin around Table I,
  // a1 for damping ratios of about 0.002 to 0.2 at these natural frequencies.
  Eigen::Vector3d lower{2e5, 20.0, 2e6};
  Eigen::Vector3d upper{2e7, 2e3, 2e8};
  double dead_zone = 0.0;                 // g0; 0 = off
};
/// Throws std::invalid_argument naming the bad value.
void validate(const AdaptiveLawParams& p);

class AdaptiveLaw {
 public:
  using State = Eigen::Matrix<double, 15, 1>;  // theta(3), R or P (9, column-major), Q(3)

  AdaptiveLaw(const AdaptiveLawParams& p, double h, const Eigen::Vector3d& theta0);

  /// Advances over one sample with (phi, z) moving linearly from the previous call's
  /// values to these. Returns the new estimate.
  const Eigen::Vector3d& step(const Eigen::Vector3d& phi, double z) noexcept;

  [[nodiscard]] const Eigen::Vector3d& theta() const noexcept { return theta_; }
  [[nodiscard]] control::PlantParameters plant() const noexcept { return {theta_[0], theta_[1], theta_[2]}; }
  /// Normalised estimation error eps * m of the last sample.
  [[nodiscard]] double normalised_error() const noexcept { return err_; }
  [[nodiscard]] bool last_in_dead_zone() const noexcept { return in_dead_zone_; }
  [[nodiscard]] const AdaptiveLawParams& params() const noexcept { return p_; }
  void reset(const Eigen::Vector3d& theta0) noexcept;
  /// Frozen: theta (and R, Q or P) held, as over a dead-zone sample; the error is still
  /// computed. RT-safe.
  void set_frozen(bool frozen) noexcept { frozen_ = frozen; }
  [[nodiscard]] bool frozen() const noexcept { return frozen_; }

 private:
  void derivative(const State& x, const Eigen::Vector3d& phi, double z, State& dx) const noexcept;

  AdaptiveLawParams p_;
  double h_;
  State x_;
  Eigen::Vector3d theta_;
  Eigen::Vector3d phi_prev_ = Eigen::Vector3d::Zero();
  double z_prev_ = 0.0;
  double err_ = 0.0;
  bool in_dead_zone_ = false;
  bool frozen_ = false;
  control::Bs3<State> bs3_{State::Zero()};
};

}  // namespace nanomrac::estimation
