#include "control/mrc_design.hpp"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <numbers>
#include <stdexcept>
#include <string>

#include <Eigen/SVD>

#include "control/butterworth.hpp"

namespace nanomrac::control {

namespace {
constexpr double kTwoPi = 2.0 * std::numbers::pi;

template <std::size_t NA, std::size_t NB>
std::array<double, NA + NB - 1> mul(const std::array<double, NA>& a, const std::array<double, NB>& b) noexcept {
  std::array<double, NA + NB - 1> c{};
  for (std::size_t i = 0; i < NA; ++i)
    for (std::size_t j = 0; j < NB; ++j) c[i + j] += a[i] * b[j];
  return c;
}

// Rp(s_bar) = s (s^2 + sqrt2 wc s + wc^2)^2 (s^2 + a1 s + a0), monic, in s_bar = s / wn.
std::array<double, kPlantOrder + 1> rp_bar(const PlantParameters& p, double omega_c, double wn) noexcept {
  const double wc = omega_c / wn;
  const std::array<double, 3> filt{wc * wc, std::numbers::sqrt2 * wc, 1.0};
  const std::array<double, 3> stage{p.a0 / (wn * wn), p.a1 / wn, 1.0};
  const std::array<double, 2> integ{0.0, 1.0};
  return mul(mul(mul(integ, filt), filt), stage);
}

// kp / wn^7 = b0 wc^4 / wn^7.
double kp_bar(const PlantParameters& p, double omega_c, double wn) noexcept {
  return p.b0 * std::pow(omega_c / wn, 4) / std::pow(wn, 3);
}

std::string fmt(double v) { return format_number(v); }
}  // namespace

std::string format_number(double v) {
  char buf[64];
  std::snprintf(buf, sizeof buf, "%.6g", v);
  return buf;
}

DesignSpec DesignSpec::paper() { return from_hz(table2::kFcHz, table2::kFmHz, table2::kFlHz, kFsHz); }

DesignSpec DesignSpec::from_hz(double fc, double fm, double fl, double fs) {
  return DesignSpec{kTwoPi * fc, kTwoPi * fm, kTwoPi * fl, fs};
}

double DesignSpec::omega_n() const { return std::cbrt(omega_c * omega_m * omega_l); }

void validate(const DesignSpec& s) {
  // A digital loop of this stage: 1 kHz (below that the 1 kHz-wide design makes no sense)
  // to 1 MHz (beyond any DAQ of this class; the RT clock's period must stay >= 1 us).
  if (!std::isfinite(s.fs) || !(s.fs >= 1e3) || !(s.fs <= 1e6))
    throw std::invalid_argument("fs = " + fmt(s.fs) + " Hz is out of range [1000, 1e6]");
  const double nyquist = s.fs / 2.0;
  auto check = [&](const char* name, double w) {
    const double f = w / kTwoPi;
    if (!std::isfinite(f) || !(f > 0.0) || !(f < nyquist))
      throw std::invalid_argument(std::string(name) + " = " + fmt(f) + " Hz is out of range: it must be in (0, " +
                                  fmt(nyquist) + ") Hz, below the Nyquist frequency fs/2");
  };
  check("fc", s.omega_c);
  check("fm", s.omega_m);
  check("fl", s.omega_l);
}

bool ThetaC::finite() const noexcept {
  for (int i = 0; i < kThetaSize; ++i)
    if (!std::isfinite(theta1[i]) || !std::isfinite(theta2[i])) return false;
  return std::isfinite(theta3) && std::isfinite(c0);
}

ScaledTheta to_scaled(const ThetaC& t, double omega_n) noexcept {
  ScaledTheta s;
  for (int k = 0; k < kThetaSize; ++k) {
    const double w = std::pow(omega_n, k - kThetaSize);  // omega_n^(k-6)
    s.theta1_bar[k] = t.theta1[kThetaSize - 1 - k] * w;
    s.theta2_bar[k] = t.theta2[kThetaSize - 1 - k] * w;
  }
  s.theta3 = t.theta3;
  s.c0 = t.c0;
  return s;
}

ThetaC from_scaled(const ScaledTheta& s, double omega_n) noexcept {
  ThetaC t;
  for (int k = 0; k < kThetaSize; ++k) {
    const double w = std::pow(omega_n, kThetaSize - k);
    t.theta1[kThetaSize - 1 - k] = s.theta1_bar[k] * w;
    t.theta2[kThetaSize - 1 - k] = s.theta2_bar[k] * w;
  }
  t.theta3 = s.theta3;
  t.c0 = s.c0;
  return t;
}

TransferFunction ReferenceModel::Wm() const { return TransferFunction(Polynomial{km_bar}, Rm_bar, omega_n); }

ReferenceModel reference_model(const DesignSpec& spec) {
  validate(spec);
  ReferenceModel m;
  m.omega_n = spec.omega_n();
  m.Lambda_bar = butterworth_polynomial(kThetaSize, spec.omega_l / m.omega_n);
  m.Rm_bar = butterworth_polynomial(kPlantOrder, spec.omega_m / m.omega_n);
  m.km_bar = std::pow(spec.omega_m / m.omega_n, kPlantOrder);  // unity DC gain
  return m;
}

const char* to_string(MapStatus s) noexcept {
  switch (s) {
    case MapStatus::kOk: return "ok";
    case MapStatus::kNonFiniteInput: return "non-finite plant parameter";
    case MapStatus::kZeroGain: return "zero high-frequency gain (b0 = 0)";
    case MapStatus::kSingular: return "singular Sylvester matrix";
    case MapStatus::kNonFiniteResult: return "non-finite theta_c";
  }
  return "unknown";
}

SylvesterMapper::SylvesterMapper(const DesignSpec& spec) : spec_(spec), omega_n_(0.0) {
  const ReferenceModel m = reference_model(spec);  // validates
  omega_n_ = m.omega_n;
  for (int k = 0; k <= kThetaSize; ++k) lambda_bar_[k] = m.Lambda_bar.coeff(k);
  for (int k = 0; k <= kPlantOrder; ++k) rm_bar_[k] = m.Rm_bar.coeff(k);
  km_bar_ = m.km_bar;
  lambda_rm_ = mul(lambda_bar_, rm_bar_);
  // The columns that do not depend on the plant: unit vectors (kp theta2_bar) and Lambda
  // (kp theta3). map() only rewrites the s^j Rp columns.
  M_.setZero();
  for (int j = 0; j < kThetaSize; ++j) M_(j, kThetaSize + j) = 1.0;
  for (int i = 0; i <= kThetaSize; ++i) M_(i, 2 * kThetaSize) = lambda_bar_[i];
  p_.setZero();
  x_.setZero();
}

MapStatus SylvesterMapper::map(const PlantParameters& p, ThetaC& out, MapInfo* info) noexcept {
  if (!std::isfinite(p.b0) || !std::isfinite(p.a1) || !std::isfinite(p.a0)) return MapStatus::kNonFiniteInput;
  if (p.b0 == 0.0) return MapStatus::kZeroGain;
  const double wn = omega_n_;
  const std::array<double, kPlantOrder + 1> rp = rp_bar(p, spec_.omega_c, wn);
  const double kpb = kp_bar(p, spec_.omega_c, wn);

  // Columns 0..5: s^j Rp (theta1_bar_j); 6..11: unit vectors (kp theta2_bar_j);
  // 12: Lambda (kp theta3). Rows: coefficients of s^0..s^12.
  for (int j = 0; j < kThetaSize; ++j)
    for (int i = 0; i <= kPlantOrder; ++i) M_(i + j, j) = rp[i];
  std::array<double, kPlantOrder + 1> diff{};
  for (int i = 0; i <= kPlantOrder; ++i) diff[i] = rp[i] - rm_bar_[i];
  const std::array<double, kSylvesterSize + 1> rhs = mul(lambda_bar_, diff);  // degree <= 12
  for (int i = 0; i < kSylvesterSize; ++i) p_[i] = rhs[i];

  lu_.compute(M_);
  const double rc = lu_.rcond();
  if (!(rc > 1e-15)) return MapStatus::kSingular;
  x_ = lu_.solve(p_);

  ScaledTheta s;
  s.theta1_bar = x_.segment<kThetaSize>(0);
  s.theta2_bar = x_.segment<kThetaSize>(kThetaSize) / kpb;
  s.theta3 = x_[2 * kThetaSize] / kpb;
  s.c0 = km_bar_ / kpb;
  out = from_scaled(s, wn);
  if (info) {
    info->rcond = rc;
    const double pn = p_.lpNorm<Eigen::Infinity>();
    info->residual = (M_ * x_ - p_).lpNorm<Eigen::Infinity>() / (pn > 0.0 ? pn : 1.0);
  }
  return out.finite() ? MapStatus::kOk : MapStatus::kNonFiniteResult;
}

bool hurwitz(const double* c, int n) noexcept {
  if (n < 1 || n > 20 || !(c[n] != 0.0)) return false;
  // Routh array on the descending coefficients, normalised to a positive leading one;
  // all first-column entries must be > 0. Rows are zero-padded.
  constexpr int kW = 12;
  double r0[kW + 1] = {}, r1[kW + 1] = {};
  const double sign = c[n] > 0.0 ? 1.0 : -1.0;
  for (int i = 0; i <= n; ++i) {
    const double v = sign * c[n - i];
    if (!std::isfinite(v) || !(v > 0.0)) return false;  // necessary: all coefficients positive
    (i % 2 == 0 ? r0 : r1)[i / 2] = v;
  }
  for (int k = 2; k <= n; ++k) {
    double next[kW + 1] = {};
    for (int i = 0; i < kW; ++i) next[i] = r0[i + 1] - r0[0] * r1[i + 1] / r1[0];
    if (!(next[0] > 0.0)) return false;
    for (int i = 0; i <= kW; ++i) {
      r0[i] = r1[i];
      r1[i] = next[i];
    }
  }
  return true;
}

const char* to_string(ThetaCheck c) noexcept {
  switch (c) {
    case ThetaCheck::kOk: return "ok";
    case ThetaCheck::kNonFinite: return "non-finite theta_c or estimate";
    case ThetaCheck::kWrongGainSign: return "b0 <= 0 (wrong sign of the high-frequency gain)";
    case ThetaCheck::kResidual: return "theta_c does not solve eq. (7) for the estimate";
    case ThetaCheck::kUnstable: return "nominal loop unstable";
  }
  return "unknown";
}

ThetaCheck SylvesterMapper::check(const PlantParameters& p, const ThetaC& theta, double tolerance) const noexcept {
  if (!theta.finite() || !std::isfinite(p.b0) || !std::isfinite(p.a1) || !std::isfinite(p.a0))
    return ThetaCheck::kNonFinite;
  if (!(p.b0 > 0.0)) return ThetaCheck::kWrongGainSign;
  const double wn = omega_n_;
  const std::array<double, kPlantOrder + 1> rp = rp_bar(p, spec_.omega_c, wn);
  const double kpb = kp_bar(p, spec_.omega_c, wn);
  const ScaledTheta s = to_scaled(theta, wn);
  std::array<double, kThetaSize + 1> cden{};
  for (int k = 0; k <= kThetaSize; ++k) cden[k] = lambda_bar_[k] - (k < kThetaSize ? s.theta1_bar[k] : 0.0);
  std::array<double, kSylvesterSize + 1> charp = mul(cden, rp);
  for (int k = 0; k <= kThetaSize; ++k)
    charp[k] -= kpb * ((k < kThetaSize ? s.theta2_bar[k] : 0.0) + s.theta3 * lambda_bar_[k]);
  const std::array<double, kSylvesterSize + 1>& want = lambda_rm_;
  double scale = 0.0, err = 0.0;
  for (int k = 0; k <= kSylvesterSize; ++k) {
    scale = std::max(scale, std::abs(want[k]));
    err = std::max(err, std::abs(charp[k] - want[k]));
  }
  if (!hurwitz(charp.data(), kSylvesterSize)) return ThetaCheck::kUnstable;
  if (!(err <= tolerance * scale)) return ThetaCheck::kResidual;
  return ThetaCheck::kOk;
}

MrcDesign design_mrc(const PlantParameters& p, const DesignSpec& spec) {
  validate(p);
  validate(spec);
  SylvesterMapper mapper(spec);
  MrcDesign d;
  MapInfo info;
  const MapStatus st = mapper.map(p, d.theta, &info);
  if (st != MapStatus::kOk) throw std::runtime_error(std::string("theta_c mapping failed: ") + to_string(st));
  d.omega_n = mapper.omega_n();
  d.residual = info.residual;
  Eigen::JacobiSVD<SylvesterMapper::Matrix> svd(mapper.matrix());
  const auto& sv = svd.singularValues();
  d.condition = sv[0] / sv[sv.size() - 1];

  // Independent check of eq. (7) with polynomial arithmetic on the mapped-back theta.
  const ReferenceModel m = reference_model(spec);
  const double wn = d.omega_n;
  const Polynomial Rp = design_plant_den_scaled(p, spec.omega_c, wn);
  const double kp_bar = design_plant_gain(p, spec.omega_c) / std::pow(wn, 7);
  const ScaledTheta s = to_scaled(d.theta, wn);
  const Polynomial t1(Eigen::VectorXd(s.theta1_bar));
  const Polynomial t2(Eigen::VectorXd(s.theta2_bar));
  const Polynomial lhs = t1 * Rp + kp_bar * (t2 + s.theta3 * m.Lambda_bar);
  const Polynomial rhs = m.Lambda_bar * (Rp - m.Rm_bar);
  const Polynomial res = lhs - rhs;
  const double scale = rhs.ascending().lpNorm<Eigen::Infinity>();
  d.bezout_residual = (res.degree() < 0 ? 0.0 : res.ascending().lpNorm<Eigen::Infinity>()) / scale;
  return d;
}

}  // namespace nanomrac::control
