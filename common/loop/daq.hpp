#pragma once
// The loop's DAQ: read the ADC at sample k, write the DAC for [k, k+1). A real card's
// driver implements the same interface. Backends:
//  - TwinDaq (here): the digital twin in-process (RT-safe: no allocation, no I/O); the
//    offline experiments (sim::run) and mrac-loop with `loop.daq: twin` run it;
//  - DdsDaq (services/loop/daq.hpp): mrac-plant over DDS in lockstep.
// The DAQ object lives as long as the configuration; start() begins a run (the twin is
// reset for it). read/write never throw: a failure is a DaqResult.

#include <atomic>
#include <cstdint>
#include <memory>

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
  /// What the DAC holds since the last write (V, as the written u): its resolution and
  /// range applied. The samples record it and the estimator adapts on it — the plant's
  /// input, as a DAQ delivers it (issue 21: on the converter's grid, so that it
  /// compresses), not the law's unquantised output.
  [[nodiscard]] virtual double held() const noexcept = 0;
  /// Best effort: put the DAC at a safe value when stopping or on a fault.
  virtual void safe(double u) noexcept = 0;
  [[nodiscard]] virtual bool saturated() const noexcept { return false; }
  /// In-process twin only: payload on/off from sample at_k (RT thread applies it).
  virtual bool set_payload(bool /*on*/, std::uint64_t /*at_k*/) noexcept { return false; }
};

/// Channel a of a converter card of several channels (a stage's axes, sampled at one instant):
/// the DAQ RunCore::tick takes for axis a. The card (loop::StageDaq in-process, DdsDaq over
/// mrac-plant) provides read_axis(a, y) — channel 0's read is the sample instant for every
/// channel —, write_axis(a, u), held_axis(a) and saturated_axis(a); all RT-safe.
template <class Card>
class CardChannel {
 public:
  CardChannel() = default;
  CardChannel(Card* c, int a) noexcept : c_(c), a_(a) {}
  DaqResult read(double& y) noexcept { return c_->read_axis(a_, y); }
  DaqResult write(double u) noexcept { return c_->write_axis(a_, u); }
  [[nodiscard]] double held() const noexcept { return c_->held_axis(a_); }
  [[nodiscard]] bool saturated() const noexcept { return c_->saturated_axis(a_); }

 private:
  Card* c_ = nullptr;
  int a_ = 0;
};

class TwinDaq final : public Daq {
 public:
  DaqResult start(std::uint64_t run_id, const twin::TwinParams& p, const std::atomic<bool>& cancel) override;
  DaqResult read(double& y) noexcept override;
  DaqResult write(double u) noexcept override;
  void safe(double) noexcept override {}
  [[nodiscard]] double held() const noexcept override { return twin_ ? twin_->dac_value() : 0.0; }
  [[nodiscard]] bool saturated() const noexcept override { return twin_ && twin_->saturated(); }
  bool set_payload(bool on, std::uint64_t at_k) noexcept override;
  /// The twin of the run in progress (null before start): what an offline run reads
  /// besides the ADC (the true position, the amplifier's voltage).
  [[nodiscard]] const twin::DigitalTwin* twin() const noexcept { return twin_.get(); }

 private:
  std::unique_ptr<twin::DigitalTwin> twin_;
  // Payload command handed to the RT thread: at_k << 1 | on, UINT64_MAX: none.
  std::atomic<std::uint64_t> payload_cmd_{UINT64_MAX};
};

}  // namespace nanomrac::loop
