#pragma once
// The loop's DAQ: read the ADC at sample k, write the DAC for [k, k+1). A real card's
// driver implements the same interface. Backends:
//  - TwinDaq: the digital twin in-process (RT-safe: no allocation, no I/O);
//  - DdsDaq: mrac-plant over DDS in lockstep (paced by the plant; DDS calls happen here,
//    which is why lockstep is not the hard-real-time mode).

#include <chrono>
#include <memory>

#include "dds/dds.hpp"
#include "idl/nanomracPubSubTypes.h"
#include "twin/twin.hpp"

namespace nanomrac::loop {

enum class DaqResult { kOk, kTimeout, kError };

class Daq {
 public:
  virtual ~Daq() = default;
  /// Starts a run; afterwards read() returns the sample at k = 0.
  [[nodiscard]] virtual DaqResult start() = 0;
  /// The ADC sample at the current k (um).
  [[nodiscard]] virtual DaqResult read(double& y) noexcept = 0;
  /// The DAC value for [k, k+1) (V); advances k.
  [[nodiscard]] virtual DaqResult write(double u) noexcept = 0;
  /// Best effort: put the DAC at a safe value when stopping or on a fault.
  virtual void safe(double u) noexcept = 0;
  [[nodiscard]] virtual bool saturated() const noexcept { return false; }
};

class TwinDaq final : public Daq {
 public:
  explicit TwinDaq(const twin::TwinParams& p) : twin_(p) {}
  DaqResult start() override { return DaqResult::kOk; }
  DaqResult read(double& y) noexcept override {
    y = twin_.read_adc();
    return DaqResult::kOk;
  }
  DaqResult write(double u) noexcept override {
    twin_.write_dac(u);
    return DaqResult::kOk;
  }
  void safe(double) noexcept override {}
  [[nodiscard]] bool saturated() const noexcept override { return twin_.saturated(); }

 private:
  twin::DigitalTwin twin_;
};

class DdsDaq final : public Daq {
 public:
  DdsDaq(dds::Participant& p, std::chrono::milliseconds timeout);
  DaqResult start() override;
  DaqResult read(double& y) noexcept override;
  DaqResult write(double u) noexcept override;
  void safe(double u) noexcept override;

 private:
  DaqResult await(std::uint64_t k) noexcept;
  dds::Writer<msg::DaqCommand, msg::DaqCommandPubSubType> cmd_;
  dds::Reader<msg::DaqSample, msg::DaqSamplePubSubType> smp_;
  std::chrono::milliseconds timeout_;
  std::uint64_t k_ = 0;
  double y_ = 0.0;
  msg::DaqCommand out_;
  msg::DaqSample in_;
};

}  // namespace nanomrac::loop
