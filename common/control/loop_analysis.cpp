#include "control/loop_analysis.hpp"

#include <cmath>
#include <numbers>
#include <stdexcept>
#include <string>

#include <Eigen/Eigenvalues>

namespace nanomrac::control {

namespace {
constexpr double kTwoPi = 2.0 * std::numbers::pi;

Complex jw(double f_hz) { return Complex(0.0, kTwoPi * f_hz); }

// Diagonal similarity balancing (Parlett-Reinsch, powers of 2), so that the eigenvalues
// of the mixed-unit closed-loop matrix are computed from a matrix of even row/column norms.
void balance(Eigen::MatrixXd& A) {
  const Eigen::Index n = A.rows();
  bool converged = false;
  for (int sweep = 0; sweep < 100 && !converged; ++sweep) {
    converged = true;
    for (Eigen::Index i = 0; i < n; ++i) {
      const double c = A.col(i).cwiseAbs().sum() - std::abs(A(i, i));
      const double r = A.row(i).cwiseAbs().sum() - std::abs(A(i, i));
      if (c == 0.0 || r == 0.0) continue;
      double f = 1.0;
      double cc = c, rr = r;
      while (cc < rr / 2.0) { cc *= 2.0; rr /= 2.0; f *= 2.0; }
      while (cc >= rr * 2.0) { cc /= 2.0; rr *= 2.0; f /= 2.0; }
      if ((cc + rr) < 0.95 * (c + r)) {
        converged = false;
        A.row(i) /= f;
        A.col(i) *= f;
      }
    }
  }
}
}  // namespace

NominalLoop::NominalLoop(const PlantParameters& plant, const DesignSpec& spec, const ThetaC& theta)
    : plant_(plant), spec_(spec), wn_(spec.omega_n()), ref_(reference_model(spec)), th_(to_scaled(theta, wn_)) {
  Rp_bar_ = design_plant_den_scaled(plant, spec.omega_c, wn_);
  kp_bar_ = design_plant_gain(plant, spec.omega_c) / std::pow(wn_, 7);
  const Polynomial t1(Eigen::VectorXd(th_.theta1_bar));
  const Polynomial t2(Eigen::VectorXd(th_.theta2_bar));
  c_den_ = ref_.Lambda_bar - t1;
  f_num_ = t2 + th_.theta3 * ref_.Lambda_bar;
}

Complex NominalLoop::Gm(Complex s) const {
  return plant_.b0 / (s * s + plant_.a1 * s + plant_.a0);
}
Complex NominalLoop::Gp(Complex s) const { return kp_bar_ / Rp_bar_(s / wn_); }
Complex NominalLoop::C(Complex s) const {
  const Complex sb = s / wn_;
  return th_.c0 * ref_.Lambda_bar(sb) / c_den_(sb);
}
Complex NominalLoop::F(Complex s) const {
  const Complex sb = s / wn_;
  return -f_num_(sb) / (th_.c0 * ref_.Lambda_bar(sb));
}
Complex NominalLoop::Wm(Complex s) const { return ref_.km_bar / ref_.Rm_bar(s / wn_); }
Complex NominalLoop::T(Complex s) const {
  const Complex c = C(s), g = Gp(s);
  return c * g / (1.0 + c * F(s) * g);
}
Complex NominalLoop::S(Complex s) const { return 1.0 / (1.0 + C(s) * F(s) * Gp(s)); }

std::vector<Complex> NominalLoop::closed_loop_poles() const {
  const StateSpace P = design_plant_ss(plant_, spec_.omega_c);
  constexpr int nf = kThetaSize;
  const int np = P.order();
  Eigen::MatrixXd Af = Eigen::MatrixXd::Zero(nf, nf);
  for (int k = 0; k + 1 < nf; ++k) Af(k, k + 1) = 1.0;
  for (int k = 0; k < nf; ++k) Af(nf - 1, k) = -ref_.Lambda_bar.coeff(k);
  Eigen::MatrixXd bf = Eigen::MatrixXd::Zero(nf, 1);
  bf(nf - 1, 0) = 1.0;
  const Eigen::RowVectorXd t1 = th_.theta1_bar.transpose();
  const Eigen::RowVectorXd t2 = th_.theta2_bar.transpose();

  const int n = np + 2 * nf;
  Eigen::MatrixXd A = Eigen::MatrixXd::Zero(n, n);
  // u = t1 z_u + t2 z_y + theta3 y (+ c0 r);  y = Cp x_p
  A.block(0, 0, np, np) = P.A + P.B * th_.theta3 * P.C;
  A.block(0, np, np, nf) = P.B * t1;
  A.block(0, np + nf, np, nf) = P.B * t2;
  A.block(np, 0, nf, np) = wn_ * bf * th_.theta3 * P.C;
  A.block(np, np, nf, nf) = wn_ * (Af + bf * t1);
  A.block(np, np + nf, nf, nf) = wn_ * bf * t2;
  A.block(np + nf, 0, nf, np) = wn_ * bf * P.C;
  A.block(np + nf, np + nf, nf, nf) = wn_ * Af;
  A /= wn_;
  balance(A);
  Eigen::EigenSolver<Eigen::MatrixXd> es(A, false);
  if (es.info() != Eigen::Success) throw std::runtime_error("closed_loop_poles: eigenvalue solver failed");
  std::vector<Complex> poles;
  for (Eigen::Index i = 0; i < es.eigenvalues().size(); ++i) poles.push_back(es.eigenvalues()[i] * wn_);
  return poles;
}

bool NominalLoop::stable() const {
  for (const Complex& p : closed_loop_poles())
    if (!(p.real() < 0.0)) return false;
  return true;
}

bool is_table1_case(const PlantParameters& p) { return p == table1::kWithPayload || p == table1::kWithoutPayload; }

std::vector<PlantParameters> payload_change_of(const PlantParameters& p) {
  if (p == table1::kWithPayload) return {table1::kWithoutPayload};
  if (p == table1::kWithoutPayload) return {table1::kWithPayload};
  constexpr PlantParameters on = table1::kWithPayload, off = table1::kWithoutPayload;
  const double rb0 = off.b0 / on.b0, ra1 = off.a1 / on.a1, ra0 = off.a0 / on.a0;
  return {{p.b0 * rb0, p.a1 * ra1, p.a0 * ra0}, {p.b0 / rb0, p.a1 / ra1, p.a0 / ra0}};
}

double UncertaintyModel::weight(double f_hz, const PlantParameters& nominal) const {
  const Complex s = jw(f_hz);
  const Complex gn = nominal.b0 / (s * s + nominal.a1 * s + nominal.a0);
  double w = 0.0;
  auto cover = [&](const Complex& ratio) {
    for (double g : {1.0 - gain_decrease, 1.0 + gain_increase}) w = std::max(w, std::abs(g * ratio - 1.0));
  };
  cover(Complex(1.0));
  auto cover_stage = [&](const PlantParameters& c) { cover((c.b0 / (s * s + c.a1 * s + c.a0)) / gn); };
  for (const PlantParameters& c : configurations) cover_stage(c);
  if (payload_change)
    for (const PlantParameters& c : payload_change_of(nominal)) cover_stage(c);
  return w;
}

void validate(const UncertaintyModel& u) {
  if (!std::isfinite(u.gain_decrease) || u.gain_decrease < 0.0 || u.gain_decrease >= 1.0)
    throw std::invalid_argument("gain decrease = " + std::to_string(u.gain_decrease) +
                                " is out of range: it must be in [0, 1)");
  if (!std::isfinite(u.gain_increase) || u.gain_increase < 0.0)
    throw std::invalid_argument("gain increase = " + std::to_string(u.gain_increase) +
                                " is out of range: it must be finite and >= 0");
  for (const PlantParameters& c : u.configurations) validate(c);
}

LoopReport analyse(const NominalLoop& loop, const UncertaintyModel& unc, const AnalysisOptions& opt) {
  const double f_hi = opt.f_hi_hz > 0.0 ? opt.f_hi_hz : loop.spec().fs / 2.0;
  const std::vector<double> grid = log_space(opt.f_lo_hz, f_hi, opt.points);
  LoopReport r;
  auto absS = [&](double f) { return std::abs(loop.S(jw(f))); };
  auto absT = [&](double f) { return std::abs(loop.T(jw(f))); };
  const double level = 1.0 / std::numbers::sqrt2;
  r.s_bandwidth_hz = first_crossing(absS, level, true, grid);
  r.s_peak = peak_of(absS, grid);
  if (opt.compute_t) {
    r.t_bandwidth_hz = first_crossing(absT, level, false, grid);
    r.t_peak = peak_of(absT, grid);
    const std::vector<double> dev_grid =
        log_space(opt.deviation_lo_hz, std::min(opt.deviation_hi_hz, f_hi), opt.points);
    for (double f : dev_grid) {
      const Complex wm = loop.Wm(jw(f));
      r.max_relative_deviation_from_wm =
          std::max(r.max_relative_deviation_from_wm, std::abs(loop.T(jw(f)) - wm) / std::abs(wm));
    }
  }

  auto robust = [&](double f) {
    const Complex s = jw(f);
    return std::abs(loop.F(s) * loop.Wm(s)) * unc.weight(f, loop.plant());
  };
  r.robustness = peak_of(robust, grid);
  r.robustness_satisfied = r.robustness.value < 1.0;

  if (opt.compute_poles) {
    r.closed_loop_poles = loop.closed_loop_poles();
    r.stable = true;
    for (const Complex& p : r.closed_loop_poles)
      if (!(p.real() < 0.0)) r.stable = false;
  }
  return r;
}

}  // namespace nanomrac::control
