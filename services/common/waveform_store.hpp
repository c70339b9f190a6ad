#pragma once
// The uploaded waveform tables a service knows (nanomrac/waveform, TRANSIENT_LOCAL: the
// gateway's UploadWaveform publishes each once, and a service started later still gets the
// last 8), by id — what a table run's axes name (loop::RunSpec::table_x, table_y, table_z). mrac-loop,
// mrac-estimator and mrac-plant each keep one and hand it to sim::scan_config (through
// SimConfig::tables) when a run starts, so that the three build the same trajectory.
// A message whose id is not its points' id (scan::table_id), or whose point count is out of
// range, is dropped and counted: a table is named by its content, never by its sender's word.
// Not for the RT thread: tables() allocates (called at a run's start).
#include <algorithm>
#include <cstdint>
#include <memory>
#include <vector>

#include "dds/dds.hpp"
#include "idl/nanomracPubSubTypes.h"
#include "scan/trajectory.hpp"
#include "sim/experiment.hpp"

namespace nanomrac::services {

class WaveformStore {
 public:
  static constexpr std::size_t kKept = 8;  // as the topic's history (deploy/dds/profiles.xml)

  explicit WaveformStore(dds::Participant& p) : reader_(p, dds::topics::kWaveform) {}

  /// Takes what arrived since the last call; the tables known (the newest kKept).
  const sim::WaveformTables& tables() {
    while (reader_.take(*in_)) {
      const std::uint32_t n = in_->points();
      if (n < 1 || n > scan::kMaxTablePoints) {
        ++dropped_;
        continue;
      }
      auto points = std::make_shared<std::vector<double>>(in_->points_um().begin(), in_->points_um().begin() + n);
      if (scan::table_id(*points) != in_->id()) {
        ++dropped_;
        continue;
      }
      if (tables_.count(in_->id()) == 0) order_.push_back(in_->id());
      tables_[in_->id()] = std::move(points);
      while (order_.size() > kKept) {
        tables_.erase(order_.front());
        order_.erase(order_.begin());
      }
    }
    return tables_;
  }
  /// Messages dropped: a count out of range, or an id that is not the points'.
  [[nodiscard]] std::uint64_t dropped() const noexcept { return dropped_; }

 private:
  dds::Reader<msg::Waveform> reader_;
  std::unique_ptr<msg::Waveform> in_ = std::make_unique<msg::Waveform>();  // 2 MB: not on a stack
  sim::WaveformTables tables_;
  std::vector<std::uint64_t> order_;  // ids, oldest first
  std::uint64_t dropped_ = 0;
};

}  // namespace nanomrac::services
