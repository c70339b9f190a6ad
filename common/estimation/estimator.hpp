#pragma once
// The indirect MRAC's estimator (Fig. 8 + the mapping theta_p -> theta_c):
// samples -> regressor filters -> adaptive law -> every N samples the Sylvester mapping,
// checked (finite, b0 > 0, nominal loop stable and solving eq. 7: SylvesterMapper::check)
// before it may replace the last good theta_c. Refusals are counted; the last good
// theta_c stays in force.
// RT contract: step() never allocates, locks or throws (tested).

#include <cstdint>

#include "control/mrc_design.hpp"
#include "estimation/adaptive_law.hpp"
#include "estimation/prefilter.hpp"
#include "estimation/regressor.hpp"

namespace nanomrac::estimation {

/// The longest interval between mappings (samples): 10 s at 40 kHz.
inline constexpr int kMaxMapEvery = 400000;

struct EstimatorConfig {
  control::DesignSpec spec = control::DesignSpec::paper();
  PrefilterSpec prefilter;
  AdaptiveLawParams law;
  int map_every = 40;            // N in [1, kMaxMapEvery] samples between mappings (the paper: 1; 40 = 1 kHz)
  double check_tolerance = 1e-6;  // relative Bezout residual accepted by the check
};
/// Throws std::invalid_argument naming the bad value.
void validate(const EstimatorConfig& c);

/// An estimate that no stage can have: non-finite, or b0 or a0 beyond 1000 x Table I, or
/// |a1| beyond 1e6 1/s (the adaptation has diverged). The offline runs and the estimator
/// service stop on it. Pure.
[[nodiscard]] bool out_of_bounds(const control::PlantParameters& p) noexcept;

class Estimator {
 public:
  struct StepResult {
    bool mapped = false;  // a mapping was attempted this sample
    bool accepted = false;
    control::MapStatus map = control::MapStatus::kOk;
    control::ThetaCheck check = control::ThetaCheck::kOk;
  };

  /// theta0: the initial estimate; its theta_c must map and pass the check (throws).
  Estimator(const EstimatorConfig& c, const control::PlantParameters& theta0);

  /// One sample: the DAC value held over the last period and the new ADC sample.
  StepResult step(double u_prev, double y) noexcept;

  [[nodiscard]] control::PlantParameters estimate() const noexcept { return law_.plant(); }
  [[nodiscard]] const control::ThetaC& theta_c() const noexcept { return good_; }
  /// Increments each time a new theta_c is accepted.
  [[nodiscard]] std::uint64_t theta_c_sequence() const noexcept { return seq_; }
  [[nodiscard]] std::uint64_t refusals() const noexcept { return refusals_; }
  /// Why the last refused mapping was refused: the mapping's status when it failed
  /// (kSingular, kZeroGain, ...), else the check's.
  [[nodiscard]] control::MapStatus last_map_failure() const noexcept { return last_map_failure_; }
  [[nodiscard]] control::ThetaCheck last_refusal() const noexcept { return last_refusal_; }
  /// "singular Sylvester matrix", "nominal loop unstable", ...: the last refusal's reason.
  [[nodiscard]] const char* last_refusal_reason() const noexcept;
  [[nodiscard]] std::uint64_t samples() const noexcept { return k_; }
  [[nodiscard]] const Regression& regression() const noexcept { return reg_; }
  [[nodiscard]] const AdaptiveLaw& law() const noexcept { return law_; }
  [[nodiscard]] const EstimatorConfig& config() const noexcept { return cfg_; }
  /// Adaptation on (default) or frozen at the current estimate (the filters and the
  /// mapping schedule go on, so resuming is smooth). RT-safe.
  void set_adapting(bool on) noexcept { law_.set_frozen(!on); }
  [[nodiscard]] bool adapting() const noexcept { return !law_.frozen(); }

  /// Maps and checks an arbitrary estimate as step() would (used by tests and by the
  /// services to vet a theta_c from elsewhere). Does not change the state.
  StepResult try_map(const control::PlantParameters& p, control::ThetaC& out) noexcept;

 private:
  EstimatorConfig cfg_;
  RegressorFilter reg_filter_;
  AdaptiveLaw law_;
  control::SylvesterMapper mapper_;
  Regression reg_;
  control::ThetaC good_;
  control::ThetaC candidate_;
  std::uint64_t seq_ = 0, refusals_ = 0, k_ = 0;
  control::ThetaCheck last_refusal_ = control::ThetaCheck::kOk;
  control::MapStatus last_map_failure_ = control::MapStatus::kOk;
};

}  // namespace nanomrac::estimation
