#pragma once
// The loop's DAQ: read the ADC at sample k, write the DAC for [k, k+1). A real card's
// driver implements the same interface. Backends:
//  - TwinDaq: the digital twin in-process (RT-safe: no allocation, no I/O);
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
#include "twin/twin.hpp"

namespace nanomrac::loop {

enum class DaqResult { kOk, kTimeout, kError, kCancelled };

class Daq {
 public:
  virtual ~Daq() = default;
  /// Starts run `run_id` with a twin of these parameters (a real card ignores them);
  /// afterwards read() returns the sample at k = 0. `cancel` makes every wait return
  /// kCancelled at once (a stop request).
  [[nodiscard]] virtual DaqResult start(std::uint64_t run_id, const twin::TwinParams& twin,
                                        const std::atomic<bool>& cancel) = 0;
  /// The ADC sample at the current k (um).
  [[nodiscard]] virtual DaqResult read(double& y) noexcept = 0;
  /// The DAC value for [k, k+1) (V); advances k.
  [[nodiscard]] virtual DaqResult write(double u) noexcept = 0;
  /// Best effort: put the DAC at a safe value when stopping or on a fault.
  virtual void safe(double u) noexcept = 0;
  [[nodiscard]] virtual bool saturated() const noexcept { return false; }
  /// In-process twin only: payload on/off from sample at_k (RT thread applies it).
  virtual bool set_payload(bool /*on*/, std::uint64_t /*at_k*/) noexcept { return false; }
};

class TwinDaq final : public Daq {
 public:
  DaqResult start(std::uint64_t run_id, const twin::TwinParams& p, const std::atomic<bool>& cancel) override;
  DaqResult read(double& y) noexcept override;
  DaqResult write(double u) noexcept override;
  void safe(double) noexcept override {}
  [[nodiscard]] bool saturated() const noexcept override { return twin_ && twin_->saturated(); }
  bool set_payload(bool on, std::uint64_t at_k) noexcept override;

 private:
  std::unique_ptr<twin::DigitalTwin> twin_;
  // Payload command handed to the RT thread: at_k << 1 | on, UINT64_MAX: none.
  std::atomic<std::uint64_t> payload_cmd_{UINT64_MAX};
};

class DdsDaq final : public Daq, private eprosima::fastdds::dds::DataReaderListener {
 public:
  DdsDaq(dds::Participant& p, std::chrono::milliseconds timeout);
  ~DdsDaq() override;
  DaqResult start(std::uint64_t run_id, const twin::TwinParams& p, const std::atomic<bool>& cancel) override;
  DaqResult read(double& y) noexcept override;
  DaqResult write(double u) noexcept override;
  void safe(double u) noexcept override;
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
