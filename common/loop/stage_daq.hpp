#pragma once
// The in-process twin of a stage of several axes (twin/stage.hpp) as the loop's converter
// card: every ADC channel and the height channel sampled at one instant, each DAC written for
// its axis. Axis a's run core ticks on channel(a) (a DAQ backend for RunCore::tick):
//   channel(0).read(): the sample instant — StageTwin::read_adc for every axis, read_height;
//   channel(a).read(): axis a's ADC of that instant;  channel(a).write(u): axis a's DAC.
// So in one tick of the loop, channel 0 is read first and every channel written once: the
// offline scan (sim::scan) and mrac-loop's raster runs tick the same object. RT-safe: read,
// write, held and saturated never allocate, lock or throw.
#include <array>

#include "loop/daq.hpp"
#include "twin/stage.hpp"

namespace nanomrac::loop {

class StageDaq {
 public:
  /// Configure time (allocates; throws std::invalid_argument as twin::validate).
  explicit StageDaq(const twin::StageParams& p) : stage_(p) {
    for (int a = 0; a < twin::kMaxStageAxes; ++a) ch_[a] = Channel(this, a);
  }
  StageDaq(const StageDaq&) = delete;
  StageDaq& operator=(const StageDaq&) = delete;

  using Channel = CardChannel<StageDaq>;
  [[nodiscard]] Channel& channel(int a) noexcept { return ch_[a]; }
  // The card's channels (CardChannel): channel 0's read is the sample instant.
  DaqResult read_axis(int a, double& y) noexcept {
    if (a == 0) {
      stage_.read_adc(adc_.data());
      height_ = stage_.read_height();
    }
    y = adc_[a];
    return DaqResult::kOk;
  }
  DaqResult write_axis(int a, double u) noexcept {
    stage_.write_axis(a, u);
    return DaqResult::kOk;
  }
  [[nodiscard]] double held_axis(int a) const noexcept { return stage_.axis(a).dac_value(); }
  [[nodiscard]] bool saturated_axis(int a) const noexcept { return stage_.axis(a).saturated(); }
  /// The height channel at the last sample instant (um).
  [[nodiscard]] double height() const noexcept { return height_; }
  [[nodiscard]] const twin::StageTwin& stage() const noexcept { return stage_; }
  /// Every DAC to its safe output at the end of a run or on a fault on any axis: for the twin,
  /// as TwinDaq::safe, nothing (the run's twin ends with it); a card writes every channel.
  void safe(double /*u*/) noexcept {}

 private:
  twin::StageTwin stage_;
  std::array<double, twin::kMaxStageAxes> adc_{};
  double height_ = 0.0;
  std::array<Channel, twin::kMaxStageAxes> ch_{};
};

}  // namespace nanomrac::loop
