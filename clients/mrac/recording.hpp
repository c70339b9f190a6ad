#pragma once
// A recorded run read back from an MCAP file of mrac-recorder (docs/recording.md): the
// run's announcement (configuration and spec), its samples in k order, the estimator's
// slots (estimates and the theta_c mapped from them), the plant's truth, the estimator commands and the
// summary — decoded with the generated types. For `mrac report` and `mrac replay`.
#include <cstdint>
#include <map>
#include <optional>
#include <string>
#include <vector>

#include "idl/nanomrac.h"
#include "mcap/mcap.hpp"
#include "scan/image.hpp"

namespace nanomrac::cli {

/// "" when every schema of the file is this build's idl/nanomrac.idl, else what differs: a
/// recording of another version, whose messages this build's types may decode differently
/// (its own schema is in the file: the nanomrac that made it, or a reader of the omgidl
/// schema such as Foxglove, decodes it as it was).
std::string other_idl(const mcap::Scan& s, const std::string& path);

struct RecordedRun {
  std::uint64_t run_id = 0;
  std::uint32_t axis = 0;                  // the stage's axis whose samples and estimates these are
  std::string other_idl;                   // other_idl() of the file
  std::optional<msg::RunInfo> info;        // the announcement (active) of the run
  std::optional<msg::RunSummary> summary;
  // Samples of the run, one per k from first_k on (duplicates dropped, gaps counted).
  std::uint64_t first_k = 0;
  std::vector<double> r, ym, y, u;
  std::uint64_t blocks = 0, sample_gaps = 0;
  // The estimator's mapping slots (nanomrac/theta_c): the estimate at each slot's k and
  // the theta_c mapped from it, in sequence (and so k) order, each once.
  std::vector<msg::ThetaSlot> slots;
  std::vector<msg::PlantTruth> truth;
  std::vector<msg::Command> estimator_commands;  // freeze / resume / reset during the run
  std::map<std::uint32_t, msg::ScanLine> lines;    // a raster's lines (nanomrac/scan/line) by number, each once
  mcap::Scan scan;
};

/// Reads the run `run_id` of `path` (0: the run with the most samples), the samples and
/// estimates of the stage's `axis` (0 x; 1 y of a run of the two-axis stage). Throws
/// std::invalid_argument naming the file when it holds no samples of that run and axis.
RecordedRun load_run(const std::string& path, std::uint64_t run_id = 0, std::uint32_t axis = 0);

/// A raster's frames, made of its recorded lines (each row where its line put it; a row no
/// line reached stays empty, NaN); the figures of each frame its completing line carried
/// (none: the frame did not complete in the file).
std::vector<scan::Frame> frames_of(const RecordedRun& rec, int pixels, int lines);

}  // namespace nanomrac::cli
