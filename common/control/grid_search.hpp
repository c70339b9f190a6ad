#pragma once
// The coarse grid search of the paper's Section IV-A over omega_m, omega_l, omega_c.
//
// A triple (fm, fl, fc) is feasible when, for every nominal configuration (default: both
// Table I cases), the MRC designed for that configuration has a stable nominal loop and
// satisfies eq. (10), ||F Wm delta_m||_inf < 1, with delta_m relative to that nominal
// (see loop_analysis.hpp). For each (fm, fl) the fc of smallest worst-case ||S||_inf
// among the feasible ones is kept (the paper's "optimal omega_c"). Among the pairs the
// choice is the one with the highest worst-case -3 dB bandwidth of S — the performance
// the paper raises omega_m and omega_l for — ties broken by the lower ||S||_inf. By
// default fl = fm (Table II has omega_m = omega_l, and the paper speaks of one "highest
// bandwidth for Wm and 1/Lambda"); tie_fm_fl = false searches them independently.
// (Taking the highest feasible fm instead would pick fm = fl = 1000 Hz, fc = 1400 Hz,
// whose S bandwidth is lower: see docs/design.md.)
// Configure time; pure.

#include <cstddef>
#include <functional>
#include <optional>
#include <vector>

#include "control/loop_analysis.hpp"

namespace nanomrac::control {

struct GridAxis {
  double lo_hz = 0.0;
  double hi_hz = 0.0;
  double step_hz = 0.0;
  [[nodiscard]] std::vector<double> values() const;  // lo, lo+step, ..., <= hi
};

struct GridSpec {
  GridAxis fm{300.0, 1500.0, 100.0};
  GridAxis fl{300.0, 1500.0, 100.0};
  GridAxis fc{500.0, 3000.0, 100.0};
  std::vector<PlantParameters> nominals{table1::kWithPayload, table1::kWithoutPayload};
  UncertaintyModel uncertainty;
  double fs = kFsHz;
  int points = 800;       // sweep points per analysis
  bool tie_fm_fl = true;  // fl = fm (the fl axis is then ignored)
};
/// Throws std::invalid_argument naming the bad axis value.
void validate(const GridSpec& g);

struct GridCandidate {
  double fm_hz = 0.0, fl_hz = 0.0, fc_hz = 0.0;
  double margin = 0.0;          // worst ||F Wm delta_m||_inf over the nominals
  double s_peak = 0.0;          // worst ||S||_inf
  double s_bandwidth_hz = 0.0;  // worst (lowest) -3 dB bandwidth of S
  bool feasible = false;
};

struct GridResult {
  std::optional<GridCandidate> best;
  std::vector<GridCandidate> per_pair;  // the best fc of every (fm, fl) pair that has a feasible one
  std::size_t evaluated = 0;
  std::size_t feasible = 0;
};

/// progress(done, total) is called after each triple when set.
GridResult grid_search(const GridSpec& g, const std::function<void(std::size_t, std::size_t)>& progress = {});

/// One triple (exposed for tests and for `mrac design --grid` reports).
GridCandidate evaluate_triple(const GridSpec& g, double fm_hz, double fl_hz, double fc_hz);

}  // namespace nanomrac::control
