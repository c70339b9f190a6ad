#pragma once
// mrac-plant as a managed node: the digital twin served over DDS in lockstep, virtual
// time, reset for every run of the loop. It follows the loop's configuration and runs
// (nanomrac/config, nanomrac/run: transient-local): unconfigured -> inactive -> active
// (a DaqCommand with start for the announced run resets the twin from the run's
// configuration and payload schedule and answers with the ADC sample at 0; each later
// DaqCommand (k, u) of that run is answered with the ADC sample at k + 1; a repeated one,
// whose answer the best-effort transport lost, is answered again) -> inactive
// when the run ends. Commands: set payload on/off at a sample index (0: at once),
// answered on CommandReply, exactly once. While a run is active the plant belongs to the
// loop whose start began it: DAQ commands of any other writer are ignored (counted,
// logged) — unless that loop is gone: no DAQ writer matched any more, or the loop announced
// a newer run whose start comes from another writer (a restarted loop); the plant then
// leaves the dead loop's run. The true state is published on
// nanomrac/plant/truth (every 400 samples) for validation.
// A raster run is served on the stage's twin (twin::StageTwin of the run's sim::plan_scan, as
// mrac-loop's in-process card and sim::scan): a command carries every axis's DAC, the answer
// every axis's ADC and the height channel of one instant. A run of one axis is a stage of one
// (the one-axis twin, bit for bit).

#include <atomic>
#include <chrono>
#include <memory>
#include <mutex>
#include <set>
#include <string>
#include <optional>

#include "dds/dds.hpp"
#include "idl/nanomracPubSubTypes.h"
#include "follower_node.hpp"
#include "twin/stage.hpp"

namespace nanomrac::services {

class PlantNode : private FollowerNode, private eprosima::fastdds::dds::DataReaderListener {
 public:
  explicit PlantNode(dds::Participant& part);
  ~PlantNode() override;
  void spin_once(std::chrono::milliseconds max_wait);
  void shutdown();
  [[nodiscard]] msg::NodeState state() const noexcept { return state_; }
  [[nodiscard]] const std::string& reason() const noexcept { return reason_; }

 private:
  // DAC commands are served on the DDS receive thread as they arrive (one thread wake-up
  // less per lockstep sample than a reading thread); state and commands on the caller's.
  void on_data_available(eprosima::fastdds::dds::DataReader* reader) override;
  void serve(const msg::DaqCommand& cmd, const std::string& writer);
  void take_state();
  void start(const msg::DaqCommand& cmd);
  msg::CommandReply execute(const msg::Command& c);
  [[nodiscard]] std::uint64_t processed() const override { return served_; }

  std::mutex mutex_;  // the twin and the run's state, between the two threads
  std::optional<msg::DaqCommand> pending_start_;  // a start whose run was not announced yet
  dds::Reader<msg::DaqCommand> daq_in_;
  dds::Writer<msg::DaqSample> daq_out_;
  dds::Writer<msg::PlantTruth> truth_;
  std::uint64_t served_ = 0, repeats_ = 0, foreign_ = 0;
  std::string owner_;                    // the writer of the run's start: the loop that owns the plant
  std::set<std::string> foreign_logged_;
  msg::DaqSample last_out_;
  std::optional<msg::RunInfo> announced_;  // the last run announced by the loop
  std::unique_ptr<twin::StageTwin> twin_;  // the run's stage (axis 0: a run of one axis's twin)
  [[nodiscard]] twin::DigitalTwin& x() noexcept { return twin_->axis(0); }
  /// The instant after write_dac (or the start): every ADC and the height into the answer.
  void sample_into(msg::DaqSample& out);
  // The run's loop went out of reach (no reader of our DAQ commands: its lease ended, a link
  // cut longer than it): the run and its twin are kept — the loop resends the command it
  // waits for when it is back, and the run resumes at that sample — until another run starts
  // or the loop announces the run's end.
  bool orphaned_ = false;
  std::uint64_t payload_at_ = UINT64_MAX;
  struct PendingPayload {
    std::uint64_t run_id;
    bool on;
    std::uint64_t at_k;
  };
  std::optional<PendingPayload> pending_payload_;
  bool payload_on_ = true;
};

}  // namespace nanomrac::services
