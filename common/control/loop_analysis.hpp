#pragma once
// Nominal closed-loop analysis of the MRC law (the paper's Section IV-A).
//
//   C(s) = c0 Lambda / (Lambda - theta1^T alpha)           feed-forward filter
//   F(s) = -(theta2^T alpha + theta3 Lambda) / (c0 Lambda)  feedback filter
//   u = C (r - F y);  T = C Gp / (1 + C F Gp);  S = 1 / (1 + C F Gp)
//   robustness test (10): || F Wm delta_m ||_inf < 1
//
// The uncertainty weight delta_m (eq. 4, Fig. 5) is built pointwise in frequency as the
// envelope of the multiplicative perturbations of the stage model that the design must
// tolerate:
//   |delta_m(jw)| = max over stages c and gains g in {1 - g_dec, 1 + g_inc} of
//                   |g Gm_c(jw) / Gm_nominal(jw) - 1|
// The stages c are the nominal itself plus any extra configurations and, as an option,
// the payload change of that nominal (payload_change_of). The default gain range [1, 1.9] is Fig. 4: the
// Table I parameters are small-signal fits, and the gain grows by over 90 % at large
// amplitude. |g r - 1| is convex in g, so the two end points bound the interval, and
// eq. (10) only needs |delta_m| on the jw axis, so this envelope is the tightest weight
// that overbounds the set (no rational fit). See docs/design.md.
//
// Configure time (allocates); pure.

#include <optional>
#include <vector>

#include "control/mrc_design.hpp"
#include "control/plant_model.hpp"
#include "control/state_space.hpp"

namespace nanomrac::control {

/// The loop of a theta_c applied to a plant (the nominal loop when theta_c was designed
/// for that plant). Evaluates everything in s_bar = s / omega_n.
class NominalLoop {
 public:
  NominalLoop(const PlantParameters& plant, const DesignSpec& spec, const ThetaC& theta);

  [[nodiscard]] Complex Gm(Complex s) const;
  [[nodiscard]] Complex Gp(Complex s) const;
  [[nodiscard]] Complex C(Complex s) const;
  [[nodiscard]] Complex F(Complex s) const;
  [[nodiscard]] Complex Wm(Complex s) const;
  [[nodiscard]] Complex T(Complex s) const;
  [[nodiscard]] Complex S(Complex s) const;

  /// Eigenvalues (rad/s) of the 19-state closed loop: plant chain (7) + the two
  /// alpha/Lambda filter banks (6 + 6), built from state-space realisations (not from the
  /// Bezout identity), so it is an independent check of the design.
  [[nodiscard]] std::vector<Complex> closed_loop_poles() const;
  [[nodiscard]] bool stable() const;

  [[nodiscard]] const PlantParameters& plant() const { return plant_; }
  [[nodiscard]] const DesignSpec& spec() const { return spec_; }
  [[nodiscard]] double omega_n() const { return wn_; }

 private:
  PlantParameters plant_;
  DesignSpec spec_;
  double wn_;
  ReferenceModel ref_;
  ScaledTheta th_;
  Polynomial Rp_bar_;
  double kp_bar_;
  Polynomial c_den_;  // Lambda - theta1^T alpha
  Polynomial f_num_;  // theta2^T alpha + theta3 Lambda
};

/// True for the two stages of Table I.
bool is_table1_case(const PlantParameters& p);

/// The stages the Table I payload change (the 15.7 g payload put on or taken off) makes
/// of a stage. For a Table I case: the other case (both configurations were identified).
/// For any other stage: that stage with the same relative change of b0, a1 and a0 as
/// between the two cases (b0 x 2.33/1.97, a1 x 131/127, a0 x 21.9/18.1: the payload's
/// mass relative to the stage's), applied both ways — multiplied (payload taken off) and
/// divided (put on) — since whether that stage carries the payload is not known.
/// See docs/design.md.
std::vector<PlantParameters> payload_change_of(const PlantParameters& nominal);

struct UncertaintyModel {
  /// Stages besides the nominal that delta_m must cover (empty: the nominal only).
  std::vector<PlantParameters> configurations;
  /// Also cover payload_change_of(nominal), relative to whichever nominal is weighed: a
  /// fixed design robust to the payload change.
  bool payload_change = false;
  /// Actuator-gain range relative to the nominal (small-signal) gain: [1 - dec, 1 + inc].
  double gain_decrease = 0.0;
  double gain_increase = 0.9;

  /// |delta_m(j 2 pi f)| for a nominal stage.
  [[nodiscard]] double weight(double f_hz, const PlantParameters& nominal) const;
};
/// Throws std::invalid_argument for a gain range outside [0, 1) (decrease) or [0, inf)
/// (increase), or an invalid configuration.
void validate(const UncertaintyModel& u);

struct AnalysisOptions {
  double f_lo_hz = 0.1;     // sweep start for bandwidths and H-infinity norms
  double f_hi_hz = 0.0;     // sweep end; 0 = fs/2
  int points = 4000;        // log-spaced sweep points (refined locally around the extremes)
  double deviation_lo_hz = 1.0;      // band of the |T - Wm| / |Wm| check
  double deviation_hi_hz = 20000.0;
  bool compute_poles = true;
  bool compute_t = true;     // T bandwidth/peak and the |T - Wm| deviation
};

struct Peak {
  double value = 0.0;
  double f_hz = 0.0;
};

struct LoopReport {
  std::optional<double> s_bandwidth_hz;  // lowest f with |S| = 1/sqrt2
  Peak s_peak;                           // ||S||_inf, absolute
  std::optional<double> t_bandwidth_hz;  // lowest f with |T| = 1/sqrt2
  Peak t_peak;
  double max_relative_deviation_from_wm = 0.0;
  std::vector<Complex> closed_loop_poles;
  bool stable = false;
  Peak robustness;                       // ||F Wm delta_m||_inf, eq. (10)
  bool robustness_satisfied = false;
};

LoopReport analyse(const NominalLoop& loop, const UncertaintyModel& unc, const AnalysisOptions& opt = {});

/// Lowest frequency in [f_lo, f_hi] where g(f) crosses `level` in the given direction,
/// found on a log grid and refined by bisection; nullopt if it never does.
template <typename G>
std::optional<double> first_crossing(G&& g, double level, bool rising, const std::vector<double>& grid);
/// Maximum of g over a log grid, refined by golden-section search around the best point.
template <typename G>
Peak peak_of(G&& g, const std::vector<double>& grid);

}  // namespace nanomrac::control

#include "control/loop_analysis_impl.hpp"
