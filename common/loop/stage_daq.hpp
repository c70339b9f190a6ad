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

  class Channel {
   public:
    Channel() = default;
    DaqResult read(double& y) noexcept {
      if (a_ == 0) {
        d_->stage_.read_adc(d_->adc_.data());
        d_->height_ = d_->stage_.read_height();
      }
      y = d_->adc_[a_];
      return DaqResult::kOk;
    }
    DaqResult write(double u) noexcept {
      d_->stage_.write_axis(a_, u);
      return DaqResult::kOk;
    }
    [[nodiscard]] double held() const noexcept { return d_->stage_.axis(a_).dac_value(); }
    [[nodiscard]] bool saturated() const noexcept { return d_->stage_.axis(a_).saturated(); }

   private:
    friend class StageDaq;
    Channel(StageDaq* d, int a) : d_(d), a_(a) {}
    StageDaq* d_ = nullptr;
    int a_ = 0;
  };

  [[nodiscard]] Channel& channel(int a) noexcept { return ch_[a]; }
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
