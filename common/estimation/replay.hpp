#pragma once
// A recorded run's samples fed again to the estimator of a run (RunEstimator, the one
// mrac-estimator runs) and compared with what was recorded: `mrac replay`, and the
// determinism property offline = distributed = replay (a replay with the recorded
// settings reproduces every recorded estimate and theta_c bit for bit).
//   estimates: the replay's at slot k against the recorded one at the same k, compared
//     by their bits (memcmp: -0.0 and NaN payloads count), relative differences kept;
//   theta_c: the replay's at sequence (k + 1) / N against the recorded one of that
//     sequence: valid_from = k + D, theta1, theta2, theta3 and c0 equal.
// Pure (no I/O): the caller reads the recording and writes the tables.
#include <cstdint>
#include <vector>

#include "estimation/run_estimator.hpp"

namespace nanomrac::estimation {

/// What a recording holds of the estimator's output, in domain types.
struct RecordedEstimate {
  std::uint64_t k = 0;
  control::PlantParameters p;
};
struct RecordedTheta {
  std::uint64_t sequence = 0;
  std::uint64_t valid_from = 0;
  control::ThetaC theta;
};

/// The recorded samples of one run from first_k on (u_k: the DAC written at k, y_k: ADC).
struct ReplayInput {
  std::uint64_t first_k = 0;
  const std::vector<double>* u = nullptr;
  const std::vector<double>* y = nullptr;
  std::vector<RecordedEstimate> estimates;  // as recorded (a repeated k: the last counts)
  std::vector<RecordedTheta> theta;         // as recorded (a repeated sequence: the last counts)
};

struct ReplayResult {
  struct Slot {
    std::uint64_t k = 0;
    control::PlantParameters replayed;
    const RecordedEstimate* recorded = nullptr;  // the recorded estimate at k, if any
  };
  std::vector<Slot> slots;  // every slot the replay published
  std::uint64_t matched = 0, identical = 0;              // recorded estimates at a replayed slot; bit-equal
  std::uint64_t theta_matched = 0, theta_identical = 0;  // recorded theta_c of a replayed sequence; equal
  double max_rel[3] = {0, 0, 0};                          // b0, a1, a0: max |replay - recorded| / |recorded|
  control::PlantParameters final_estimate;
  std::uint64_t restarts = 0;
  bool all_identical = false;  // every recorded estimate and theta_c matched and equal
};

/// Runs RunEstimator(cfg, p0, adapt, map_every, theta_delay) over the samples. The result's
/// slots point into in.estimates: keep `in` alive while they are used.
ReplayResult replay(const ReplayInput& in, const EstimatorConfig& cfg, const control::PlantParameters& p0, bool adapt,
                    std::uint64_t map_every, std::uint64_t theta_delay);

}  // namespace nanomrac::estimation
