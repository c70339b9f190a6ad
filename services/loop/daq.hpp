#pragma once
// The loop's DAQ over DDS (the interface and the in-process twin: common/loop/daq.hpp):
//  - DdsDaq: mrac-plant over DDS in lockstep (paced by the plant; DDS calls happen here,
//    which is why lockstep is not the hard-real-time mode). Best-effort topics with
//    retransmission: a command unanswered for kResendUs is sent again, and the plant
//    answers a repeated command (same run, same k) again without stepping the twin. The
//    run is bound to the plant whose answer to its start came first: ADC samples from
//    any other writer are ignored (counted).
//  - the same, as a converter card of several channels (start_stage: a scan's axes): every
//    axis's DAC goes out in one command once the last axis has written, and the answer is
//    every ADC and the height channel of one instant, as loop::StageDaq's in-process card
//    (common/loop/stage_daq.hpp) and mrac-plant's StageTwin.
// The DAQ object lives as long as the configuration; start() begins a run (the twin is
// reset for it). read/write never throw: a failure is a DaqResult.

#include <array>
#include <atomic>
#include <chrono>
#include <memory>
#include <optional>
#include <string>

#include <fastdds/dds/subscriber/DataReaderListener.hpp>

#include "dds/dds.hpp"
#include "idl/nanomracPubSubTypes.h"
#include "loop/daq.hpp"
#include "twin/stage.hpp"

namespace nanomrac::loop {

class DdsDaq final : public Daq, private eprosima::fastdds::dds::DataReaderListener {
 public:
  DdsDaq(dds::Participant& p, std::chrono::milliseconds timeout);
  ~DdsDaq() override;
  DaqResult start(std::uint64_t run_id, const twin::TwinParams& p, const std::atomic<bool>& cancel) override;
  /// A run of the stage's p.axes axes (each axis's DAC model from p.axis[a]); afterwards
  /// channel(a) reads and writes axis a (the plant serves the run's StageTwin).
  DaqResult start_stage(std::uint64_t run_id, const twin::StageParams& p, const std::atomic<bool>& cancel);
  DaqResult read(double& y) noexcept override { return read_axis(0, y); }
  DaqResult write(double u) noexcept override { return write_axis(0, u); }

  /// Axis a of a stage run (loop::CardChannel, as loop::StageDaq's): channel 0's read latches
  /// the instant the last write (or the start) fetched; the last axis's write sends every DAC
  /// and waits for the next instant. RT contract as read/write.
  using Channel = CardChannel<DdsDaq>;
  [[nodiscard]] Channel& channel(int a) noexcept { return ch_[a]; }
  DaqResult read_axis(int a, double& y) noexcept;
  DaqResult write_axis(int a, double u) noexcept;
  [[nodiscard]] double held_axis(int a) const noexcept { return held_[a]; }
  [[nodiscard]] bool saturated_axis(int /*a*/) const noexcept { return false; }  // the plant's twin's, not known here
  /// The height channel of the instant channel 0 read (um).
  [[nodiscard]] double height() const noexcept { return height_; }
  void safe(double u) noexcept override;
  /// The run's twin (mrac-plant) holds what its DAC model holds: the same quantiser, applied
  /// in write().
  [[nodiscard]] double held() const noexcept override { return held_[0]; }
  [[nodiscard]] std::uint64_t resends() const noexcept { return resends_; }
  [[nodiscard]] std::uint64_t foreign_samples() const noexcept { return foreign_.load(); }
  /// A mrac-plant reads our DAQ commands and its samples reach us: a run can start (a
  /// writer can match before its reader, so both directions count).
  [[nodiscard]] bool matched() const { return cmd_.matched() >= 1 && smp_.matched() >= 1; }
  /// A new configuration's DAQ timeout (between runs only: the RT thread reads it).
  void set_timeout(std::chrono::milliseconds t) noexcept { timeout_ = t; }

 private:
  DaqResult begin(std::uint64_t run_id, const std::atomic<bool>& cancel);
  DaqResult await(std::uint64_t k, std::chrono::milliseconds timeout) noexcept;
  // ADC samples are taken on the DDS receive thread as they arrive and handed over in
  // two atomics (the awaiting thread polls them: no thread wake-up per sample).
  void on_data_available(eprosima::fastdds::dds::DataReader* reader) override;
  static constexpr int kSpinUs = 2000;
  static constexpr int kResendUs = 20000;
  dds::Writer<msg::DaqCommand> cmd_;
  dds::Reader<msg::DaqSample> smp_;
  std::chrono::milliseconds timeout_;
  int axes_ = 1;                                          // the run's channels
  std::array<twin::TwinParams, twin::kMaxStageAxes> twin_;  // each axis's, from start()
  std::array<double, twin::kMaxStageAxes> held_{};        // twin::dac_held of each axis's last write
  // The instant the last await fetched (the next one, once the last axis has written), and the
  // instant channel 0's read took (the tick's: a card's channels of one instant).
  std::array<double, twin::kMaxStageAxes> fetched_y_{}, y_{};
  double fetched_height_ = 0.0, height_ = 0.0;
  std::array<Channel, twin::kMaxStageAxes> ch_{};
  const std::atomic<bool>* cancel_ = nullptr;
  std::atomic<std::uint64_t> run_id_{0};
  std::uint64_t k_ = 0, resends_ = 0;
  msg::DaqCommand out_;
  msg::DaqSample in_;                         // the receive thread's
  std::atomic<std::uint64_t> ready_k_{UINT64_MAX};  // k of the sample in ready_y_ (UINT64_MAX: none)
  // The instant's channels (stored before ready_k_ is released; a newer instant cannot come
  // before our next command, and a repeated answer carries the same values).
  std::array<std::atomic<double>, twin::kMaxStageAxes> ready_y_{};
  std::atomic<double> ready_height_{0.0};
  std::string plant_;                          // the run's plant (writer id); the receive thread's
  std::atomic<std::uint64_t> foreign_{0};      // samples of the run from other writers
};

}  // namespace nanomrac::loop
