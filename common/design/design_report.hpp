#pragma once
// One MRC design query and its analysis — what `mrac design --json` prints and what the
// gateway's design and validate calls answer, from the same code so that the numbers are
// the same (Sections III-B and IV-A of the paper):
//   theta_c from the Sylvester/Bezout mapping (13x13, eqs. (6)-(7));
//   S = 1 / (1 + C F Gp) and T = C Gp / (1 + C F Gp): -3 dB bandwidths, ||S||inf and where;
//   the closed-loop poles (stability) and the robustness test (10), ||F Wm delta_m||inf < 1,
//   also with the payload change in delta_m (control::payload_change_of: for a stage that
//   is not a Table I case, the Table I change scaled to it).
// Frequencies in Hz here (rad/s in common/control). Configure time; allocates.

#include <complex>
#include <vector>

#include <nlohmann/json.hpp>

#include "control/loop_analysis.hpp"
#include "control/mrc_design.hpp"
#include "control/plant_model.hpp"

namespace nanomrac::design {

struct DesignQuery {
  control::PlantParameters plant = control::table1::kWithPayload;
  double fc_hz = control::table2::kFcHz;
  double fm_hz = control::table2::kFmHz;
  double fl_hz = control::table2::kFlHz;
  double fs_hz = control::kFsHz;
  double gain_increase = 0.9;   // actuator-gain range covered by delta_m: [1 - dec, 1 + inc]
  double gain_decrease = 0.0;
  bool payload_change = false;  // delta_m also covers control::payload_change_of(plant)

  [[nodiscard]] control::DesignSpec spec() const {
    return control::DesignSpec::from_hz(fc_hz, fm_hz, fl_hz, fs_hz);
  }
  [[nodiscard]] control::UncertaintyModel uncertainty() const;
};

/// Plant, spec and uncertainty ranges; throws std::invalid_argument naming the value.
void validate(const DesignQuery& q);

struct DesignAnalysis {
  control::MrcDesign design;
  control::LoopReport report;
  control::LoopReport payload_report;  // eq. (10) with the payload change in delta_m
  control::NominalLoop loop;
};

/// Designs and analyses; throws std::invalid_argument when the mapping fails (singular
/// Sylvester matrix, zero gain), naming the plant. An unstable loop is reported, not thrown.
DesignAnalysis analyse(const DesignQuery& q);

/// The `mrac design --json` document.
nlohmann::json to_json(const DesignQuery& q, const DesignAnalysis& a);

struct BodePoint {
  double f_hz;
  std::complex<double> T, S, Wm;
};
/// n log-spaced points of T, S and Wm in [f_lo_hz, f_hi_hz].
std::vector<BodePoint> bode(const DesignAnalysis& a, double f_lo_hz, double f_hi_hz, int n);

}  // namespace nanomrac::design
