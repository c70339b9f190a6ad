#include "loop/daq.hpp"

namespace nanomrac::loop {

DaqResult TwinDaq::start(std::uint64_t, const twin::TwinParams& p, const std::atomic<bool>&) {
  twin_ = std::make_unique<twin::DigitalTwin>(p);
  payload_cmd_.store(UINT64_MAX);
  return DaqResult::kOk;
}

DaqResult TwinDaq::read(double& y) noexcept {
  const std::uint64_t cmd = payload_cmd_.load(std::memory_order_acquire);
  if (cmd != UINT64_MAX && twin_->sample() >= (cmd >> 1)) {
    twin_->set_payload((cmd & 1u) != 0);
    payload_cmd_.store(UINT64_MAX, std::memory_order_release);
  }
  y = twin_->read_adc();
  return DaqResult::kOk;
}

DaqResult TwinDaq::write(double u) noexcept {
  twin_->write_dac(u);
  return DaqResult::kOk;
}

bool TwinDaq::set_payload(bool on, std::uint64_t at_k) noexcept {
  payload_cmd_.store((at_k << 1) | (on ? 1u : 0u), std::memory_order_release);
  return true;
}

}  // namespace nanomrac::loop
