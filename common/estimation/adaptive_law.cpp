#include "estimation/adaptive_law.hpp"

#include "control/mrc_design.hpp"

#include <cmath>
#include <stdexcept>

namespace nanomrac::estimation {

LawKind parse_law_kind(const std::string& name) {
  if (name == "integral") return LawKind::kIntegral;
  if (name == "gradient") return LawKind::kGradient;
  if (name == "least-squares") return LawKind::kLeastSquares;
  throw std::invalid_argument("adaptive law '" + name + "' is unknown (allowed: integral, gradient, least-squares)");
}

const char* to_string(LawKind k) noexcept {
  switch (k) {
    case LawKind::kIntegral: return "integral";
    case LawKind::kGradient: return "gradient";
    case LawKind::kLeastSquares: return "least-squares";
  }
  return "?";
}

void validate(const AdaptiveLawParams& p) {
  auto pos = [](const std::string& name, double v, double hi = 1e300) {
    if (!std::isfinite(v) || !(v > 0.0) || !(v <= hi))
      throw std::invalid_argument(name + " = " + control::format_number(v) + " is out of range (0, " +
                                  (hi < 1e300 ? control::format_number(hi) : std::string("inf")) + "]");
  };
  // Physically meaningful ranges: a forgetting rate up to 1000 1/s (1 ms memory), the
  // normalisation up to 1e3, gains up to 1e12 (5 orders of magnitude above the paper's).
  pos("estimator.kappa", p.kappa, 1e3);
  pos("estimator.alpha0", p.alpha0, 1e3);
  for (int i = 0; i < 3; ++i) pos("estimator.gamma[" + std::to_string(i) + "]", p.gamma[i], 1e12);
  if (!std::isfinite(p.ls_forgetting) || p.ls_forgetting < 0.0)
    throw std::invalid_argument("least-squares forgetting = " + std::to_string(p.ls_forgetting) + " must be >= 0");
  pos("least-squares P bound", p.ls_p_max);
  if (!std::isfinite(p.dead_zone) || p.dead_zone < 0.0 || p.dead_zone > 1e12)
    throw std::invalid_argument("estimator.dead_zone = " + control::format_number(p.dead_zone) +
                                " is out of range [0, 1e12]");
  if (p.projection) {
    const char* names[3] = {"b0", "a1", "a0"};
    for (int i = 0; i < 3; ++i)
      if (!(p.lower[i] < p.upper[i]) || !std::isfinite(p.lower[i]) || !std::isfinite(p.upper[i]))
        throw std::invalid_argument(std::string("projection bounds for ") + names[i] + " = [" +
                                    std::to_string(p.lower[i]) + ", " + std::to_string(p.upper[i]) +
                                    "] are invalid: need finite lower < upper");
    if (!(p.lower[0] > 0.0) || !(p.lower[2] > 0.0))
      throw std::invalid_argument("projection lower bounds of b0 and a0 must be > 0 (physical stage)");
  }
}

AdaptiveLaw::AdaptiveLaw(const AdaptiveLawParams& p, double h, const Eigen::Vector3d& theta0) : p_(p), h_(h) {
  validate(p);
  if (!(h > 0.0)) throw std::invalid_argument("adaptive law step h must be > 0");
  reset(theta0);
}

void AdaptiveLaw::reset(const Eigen::Vector3d& theta0) noexcept {
  x_.setZero();
  x_.head<3>() = theta0;
  if (p_.kind == LawKind::kLeastSquares) {
    Eigen::Map<Eigen::Matrix3d> P(x_.data() + 3);
    P = p_.gamma.asDiagonal();
  }
  theta_ = theta0;
  phi_prev_.setZero();
  z_prev_ = 0.0;
}

void AdaptiveLaw::derivative(const State& x, const Eigen::Vector3d& phi, double z, State& dx) const noexcept {
  const Eigen::Vector3d th = x.head<3>();
  const double m2 = 1.0 + p_.alpha0 * phi.squaredNorm();
  Eigen::Vector3d dth;
  dx.setZero();
  switch (p_.kind) {
    case LawKind::kIntegral: {
      const Eigen::Map<const Eigen::Matrix3d> R(x.data() + 3);
      const Eigen::Vector3d Q = x.tail<3>();
      dth = -(p_.gamma.asDiagonal() * (R * th + Q));
      Eigen::Map<Eigen::Matrix3d> dR(dx.data() + 3);
      dR = -p_.kappa * R + (phi * phi.transpose()) / m2;
      dx.tail<3>() = -p_.kappa * Q - (z / m2) * phi;
      break;
    }
    case LawKind::kGradient: {
      const double eps = (z - th.dot(phi)) / m2;
      dth = p_.gamma.cwiseProduct(phi) * eps;
      break;
    }
    case LawKind::kLeastSquares: {
      const Eigen::Map<const Eigen::Matrix3d> P(x.data() + 3);
      const double eps = (z - th.dot(phi)) / m2;
      dth = P * phi * eps;
      const Eigen::Vector3d Pphi = P * phi;
      Eigen::Map<Eigen::Matrix3d> dP(dx.data() + 3);
      dP = -(Pphi * Pphi.transpose()) / m2;
      if (P.norm() <= p_.ls_p_max) dP += p_.ls_forgetting * P;
      break;
    }
  }
  if (p_.projection)
    for (int i = 0; i < 3; ++i)
      if ((th[i] <= p_.lower[i] && dth[i] < 0.0) || (th[i] >= p_.upper[i] && dth[i] > 0.0)) dth[i] = 0.0;
  dx.head<3>() = dth;
}

const Eigen::Vector3d& AdaptiveLaw::step(const Eigen::Vector3d& phi, double z) noexcept {
  const double m = std::sqrt(1.0 + p_.alpha0 * phi.squaredNorm());
  err_ = (z - theta_.dot(phi)) / m;
  in_dead_zone_ = p_.dead_zone > 0.0 && std::abs(err_) < p_.dead_zone;
  if (!in_dead_zone_ && !frozen_) {
    const Eigen::Vector3d phi0 = phi_prev_, dphi = phi - phi_prev_;
    const double z0 = z_prev_, dz = z - z_prev_;
    const double h = h_;
    bs3_.step(
        [&](double t, const State& x, State& dx) noexcept {
          const double c = t / h;
          derivative(x, phi0 + c * dphi, z0 + c * dz, dx);
        },
        0.0, h_, x_);
    if (p_.projection) x_.head<3>() = x_.head<3>().cwiseMax(p_.lower).cwiseMin(p_.upper);
    theta_ = x_.head<3>();
  }
  phi_prev_ = phi;
  z_prev_ = z;
  return theta_;
}

}  // namespace nanomrac::estimation
