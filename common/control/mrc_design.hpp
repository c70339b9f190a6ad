#pragma once
// Model reference control design of the paper's Section III-B and the mapping
// theta_p = [b0, a1, a0] -> theta_c = [theta1, theta2, theta3, c0] of eqs. (6)-(7).
//
// Symbols (units um, V, s):
//   Wm(s) = km / Rm(s)      reference model: 7th-order Butterworth at omega_m, km = omega_m^7
//   Lambda(s)               output filter polynomial: monic, degree 6, Butterworth roots of radius omega_l
//   alpha(s) = [s^5 ... 1]  so theta1, theta2 are stored s^5 first, as in the paper
//   c0 = km / kp                                                       eq. (6)
//   theta1^T alpha Rp + kp (theta2^T alpha + theta3 Lambda) = Lambda (Rp - Rm)   eq. (7), Zp = 1, Lambda0 = Lambda
//
// Eq. (7) is a 13x13 Sylvester system. It is solved in s_bar = s / omega_n with the
// unknowns scaled to O(1), which takes the matrix from ~45 orders of magnitude of
// spread to a condition number of order 1e2..1e4; theta is mapped back afterwards.

#include <array>

#include <Eigen/Core>
#include <Eigen/LU>

#include "control/plant_model.hpp"
#include "control/polynomial.hpp"
#include "control/transfer_function.hpp"

namespace nanomrac::control {

inline constexpr int kPlantOrder = 7;                   // n_p
inline constexpr int kThetaSize = kPlantOrder - 1;      // length of alpha(s)
inline constexpr int kSylvesterSize = 2 * kPlantOrder - 1;

/// The paper's tuning (Table II) and sampling rate: the one place of these defaults.
namespace table2 {
inline constexpr double kFcHz = 1100.0;  // AA/reconstruction filters
inline constexpr double kFmHz = 900.0;   // reference model
inline constexpr double kFlHz = 900.0;   // Lambda
}  // namespace table2
inline constexpr double kFsHz = 40000.0;  // 40 kHz (Section V)

/// Control-law tuning (Table II) and the sampling rate.
struct DesignSpec {
  double omega_c = 0.0;  // AA/reconstruction cut-off (rad/s)
  double omega_m = 0.0;  // reference-model cut-off (rad/s)
  double omega_l = 0.0;  // Lambda root radius (rad/s)
  double fs = kFsHz;     // sampling rate (Hz)

  /// Table II: fc = 1100 Hz, fm = fl = 900 Hz; fs = 40 kHz.
  static DesignSpec paper();
  static DesignSpec from_hz(double fc, double fm, double fl, double fs = kFsHz);
  /// Frequency used to scale s (rad/s): geometric mean of omega_c, omega_m, omega_l.
  [[nodiscard]] double omega_n() const;
};

/// A number for an error message: 6 significant digits, so that an absurd value (1e308)
/// is named, not echoed in 300 digits.
std::string format_number(double v);

/// Throws std::invalid_argument naming the bad value and its allowed range (all finite
/// and > 0; omega_c, omega_m, omega_l below the Nyquist frequency pi fs).
void validate(const DesignSpec& spec);

/// theta_c in the paper's units and ordering: theta1[0], theta2[0] multiply s^5/Lambda.
struct ThetaC {
  std::array<double, kThetaSize> theta1{};
  std::array<double, kThetaSize> theta2{};
  double theta3 = 0.0;
  double c0 = 0.0;
  [[nodiscard]] bool finite() const noexcept;
};

/// The same parameters as the law uses them, for the scaled filter states
/// z_k = omega_n^(6-k) d^k w/dt^k: entries in ascending power k = 0..5.
struct ScaledTheta {
  Eigen::Matrix<double, kThetaSize, 1> theta1_bar;
  Eigen::Matrix<double, kThetaSize, 1> theta2_bar;
  double theta3 = 0.0;
  double c0 = 0.0;
};
ScaledTheta to_scaled(const ThetaC& theta, double omega_n) noexcept;
ThetaC from_scaled(const ScaledTheta& s, double omega_n) noexcept;

/// Wm and Lambda for a spec, in s_bar = s / omega_n.
struct ReferenceModel {
  Polynomial Lambda_bar;  // monic, degree 6
  Polynomial Rm_bar;      // monic, degree 7
  double km_bar = 0.0;    // km / omega_n^7
  double omega_n = 1.0;
  [[nodiscard]] TransferFunction Wm() const;
};
ReferenceModel reference_model(const DesignSpec& spec);

enum class MapStatus { kOk, kNonFiniteInput, kZeroGain, kSingular, kNonFiniteResult };
const char* to_string(MapStatus s) noexcept;

/// Routh–Hurwitz test: true when every root of c[0] + c[1] s + ... + c[n] s^n has a
/// negative real part (n <= 20). RT-safe (fixed arrays, no allocation).
[[nodiscard]] bool hurwitz(const double* c, int n) noexcept;

enum class ThetaCheck { kOk, kNonFinite, kWrongGainSign, kResidual, kUnstable };
const char* to_string(ThetaCheck c) noexcept;

/// Diagnostics of one Sylvester solve (scaled system).
struct MapInfo {
  double residual = 0.0;  // ||M x - p||_inf / ||p||_inf
  double rcond = 0.0;     // LU estimate of 1 / cond_1(M)
};

/// Allocation-free mapping theta_p -> theta_c for a fixed spec: fixed-size matrices,
/// no exceptions in map(). RT-safe (about 1 us on this machine; see docs/benchmarks.md).
class SylvesterMapper {
 public:
  using Matrix = Eigen::Matrix<double, kSylvesterSize, kSylvesterSize>;
  using Vector = Eigen::Matrix<double, kSylvesterSize, 1>;

  explicit SylvesterMapper(const DesignSpec& spec);  // validates spec (throws)

  [[nodiscard]] MapStatus map(const PlantParameters& p, ThetaC& out, MapInfo* info = nullptr) noexcept;

  /// The check applied to every theta_c before it may reach the law: finite, kp > 0 (the
  /// sign of the high-frequency gain is known), and the nominal loop of theta_c on the
  /// plant estimate p stable, i.e. the degree-13 factor
  ///   (Lambda - theta1^T alpha) Rp - kp (theta2^T alpha + theta3 Lambda)
  /// of the closed-loop characteristic polynomial Hurwitz (Routh, in s_bar) and equal to
  /// Lambda Rm within `tolerance` (relative, coefficient-wise). RT-safe.
  [[nodiscard]] ThetaCheck check(const PlantParameters& p, const ThetaC& theta, double tolerance = 1e-6) const noexcept;
  [[nodiscard]] const DesignSpec& spec() const noexcept { return spec_; }
  [[nodiscard]] double omega_n() const noexcept { return omega_n_; }
  /// The scaled Sylvester matrix and right-hand side of the last map() call.
  [[nodiscard]] const Matrix& matrix() const noexcept { return M_; }
  [[nodiscard]] const Vector& rhs() const noexcept { return p_; }

 private:
  DesignSpec spec_;
  double omega_n_;
  std::array<double, kThetaSize + 1> lambda_bar_{};   // ascending, monic
  std::array<double, kPlantOrder + 1> rm_bar_{};      // ascending, monic
  double km_bar_ = 0.0;
  std::array<double, kSylvesterSize + 1> lambda_rm_{};  // Lambda_bar Rm_bar, the loop the check expects
  Matrix M_;
  Vector p_;
  Vector x_;
  Eigen::PartialPivLU<Matrix> lu_;
};

/// A full design with diagnostics (configure time).
struct MrcDesign {
  ThetaC theta;
  double omega_n = 1.0;
  double residual = 0.0;   // relative residual of the scaled Sylvester system
  double condition = 0.0;  // 2-norm condition number of the scaled Sylvester matrix (SVD)
  /// Bezout residual of eq. (7) recomputed with the unscaled theta, relative to the
  /// largest coefficient of the right-hand side (in s_bar).
  double bezout_residual = 0.0;
};

/// Validates both inputs and maps; throws std::invalid_argument / std::runtime_error
/// with the reason (bad value, singular system).
MrcDesign design_mrc(const PlantParameters& p, const DesignSpec& spec);

}  // namespace nanomrac::control
