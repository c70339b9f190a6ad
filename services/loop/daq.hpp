#pragma once
// The loop's DAQ over DDS (the interface and the in-process twin: common/loop/daq.hpp):
//  - DdsDaq: mrac-plant over DDS in lockstep (paced by the plant; DDS calls happen here,
//    which is why lockstep is not the hard-real-time mode). Best-effort topics with
//    retransmission: a command unanswered for kResendUs is sent again, and the plant
//    answers a repeated command (same run, same k) again without stepping the twin. The
//    run is bound to the plant whose answer to its start came first: ADC samples from
//    any other writer are ignored (counted).
// The DAQ object lives as long as the configuration; start() begins a run (the twin is
// reset for it). read/write never throw: a failure is a DaqResult.

#include <atomic>
#include <chrono>
#include <memory>
#include <optional>
#include <string>

#include <fastdds/dds/subscriber/DataReaderListener.hpp>

#include "dds/dds.hpp"
#include "idl/nanomracPubSubTypes.h"
#include "loop/daq.hpp"

namespace nanomrac::loop {

class DdsDaq final : public Daq, private eprosima::fastdds::dds::DataReaderListener {
 public:
  DdsDaq(dds::Participant& p, std::chrono::milliseconds timeout);
  ~DdsDaq() override;
  DaqResult start(std::uint64_t run_id, const twin::TwinParams& p, const std::atomic<bool>& cancel) override;
  DaqResult read(double& y) noexcept override;
  DaqResult write(double u) noexcept override;
  void safe(double u) noexcept override;
  /// The run's twin (mrac-plant) holds what its DAC model holds: the same quantiser, applied
  /// in write().
  [[nodiscard]] double held() const noexcept override { return held_; }
  [[nodiscard]] std::uint64_t resends() const noexcept { return resends_; }
  [[nodiscard]] std::uint64_t foreign_samples() const noexcept { return foreign_.load(); }
  /// A mrac-plant reads our DAQ commands and its samples reach us: a run can start (a
  /// writer can match before its reader, so both directions count).
  [[nodiscard]] bool matched() const { return cmd_.matched() >= 1 && smp_.matched() >= 1; }
  /// A new configuration's DAQ timeout (between runs only: the RT thread reads it).
  void set_timeout(std::chrono::milliseconds t) noexcept { timeout_ = t; }

 private:
  DaqResult await(std::uint64_t k, std::chrono::milliseconds timeout) noexcept;
  // ADC samples are taken on the DDS receive thread as they arrive and handed over in
  // two atomics (the awaiting thread polls them: no thread wake-up per sample).
  void on_data_available(eprosima::fastdds::dds::DataReader* reader) override;
  static constexpr int kSpinUs = 2000;
  static constexpr int kResendUs = 20000;
  dds::Writer<msg::DaqCommand> cmd_;
  dds::Reader<msg::DaqSample> smp_;
  std::chrono::milliseconds timeout_;
  twin::TwinParams twin_;  // the run's, from start()
  double held_ = 0.0;      // twin::dac_held of the last write
  const std::atomic<bool>* cancel_ = nullptr;
  std::atomic<std::uint64_t> run_id_{0};
  std::uint64_t k_ = 0, resends_ = 0;
  double y_ = 0.0;
  msg::DaqCommand out_;
  msg::DaqSample in_;                         // the receive thread's
  std::atomic<std::uint64_t> ready_k_{UINT64_MAX};  // k of the sample in ready_y_ (UINT64_MAX: none)
  std::atomic<double> ready_y_{0.0};
  std::string plant_;                          // the run's plant (writer id); the receive thread's
  std::atomic<std::uint64_t> foreign_{0};      // samples of the run from other writers
};

}  // namespace nanomrac::loop
