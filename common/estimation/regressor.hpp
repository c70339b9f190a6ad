#pragma once
// Regressor and output filters of the paper's Section IV-B (Fig. 8):
//   phi = [Wr Wa Wp u_dac, -s Wp y, -Wp y],   z = s^2 Wp y
// so that z = theta_p^T phi with theta_p = [b0, a1, a0] for the design plant (eq. 8).
//
// Both banks are integrated with BS3 (LinearBs3, `substeps` BS3 steps per sample folded
// into one matrix, so sub-stepping costs nothing at run time). The DAC value is a
// zero-order hold, so the u bank sees it exactly; y is a point sample, so the y bank
// interpolates it with a cubic through the last four samples instead of holding it,
// which would delay y by half a sample relative to u and bias the estimates. The cost
// is one sample of latency: step(u_prev, y_k) advances the filters over
// [t_{k-1}, t_k] and returns phi(t_k), z(t_k).
//
// RT contract: step() never allocates, locks or throws.

#include <Eigen/Core>

#include "control/linear_bs3.hpp"
#include "control/transfer_function.hpp"

namespace nanomrac::estimation {

struct Regression {
  Eigen::Vector3d phi = Eigen::Vector3d::Zero();
  double z = 0.0;
};

class RegressorFilter {
 public:
  /// Wp: pre-filter; omega_c: AA/reconstruction cut-off (rad/s); fs: sample rate (Hz).
  RegressorFilter(const control::TransferFunction& Wp, double omega_c, double fs, int substeps = 4);

  /// u_prev: DAC value held over [t_{k-1}, t_k] (V); y: sample at t_k (um).
  Regression step(double u_prev, double y) noexcept;
  void reset() noexcept;

 private:
  control::LinearBs3 ubank_;
  control::LinearBs3 ybank_;
  Eigen::RowVectorXd cu_;
  Eigen::RowVectorXd cy0_, cy1_, cy2_;  // outputs Wp y, s Wp y, s^2 Wp y
  double dy0_ = 0, dy1_ = 0, dy2_ = 0;  // their feedthroughs
  Eigen::VectorXd xu_, xy_;
  double y_hist_[3] = {0.0, 0.0, 0.0};  // y_{k-3}, y_{k-2}, y_{k-1}
};

}  // namespace nanomrac::estimation
