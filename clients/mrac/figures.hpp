#pragma once
// The paper's figures as PNGs (gnuplot): PREFIX_estimates.png (Fig. 10: b0, a1, a0 over
// time, the truth dashed) and PREFIX_response.png (Fig. 11: r, y_m, y and e = y - y_m over
// the last two reference periods). `mrac sim --plot` draws them from an offline run,
// `mrac report` from a recording.
#include <string>

#include "control/plant_model.hpp"
#include "sim/experiment.hpp"

namespace nanomrac::cli {

struct FigureInfo {
  std::string name;             // the experiment, for the title
  double amplitude_um = 0.0;
  double fr_hz = 50.0;
  bool has_change = false;
  double change_time_s = 0.0;
  control::PlantParameters truth_before, truth_after;
};

/// Trace: t, r, ym, y, b0, a1, a0 are used (y_true, u not). Throws std::runtime_error when
/// gnuplot fails.
void write_figures(const std::string& prefix, const sim::Trace& tr, const FigureInfo& c);

}  // namespace nanomrac::cli
