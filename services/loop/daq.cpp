#include "daq.hpp"

#include <thread>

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

DdsDaq::DdsDaq(dds::Participant& p, std::chrono::milliseconds timeout)
    : cmd_(p, dds::topics::kDaqCommand), smp_(p, dds::topics::kDaqSample), timeout_(timeout) {}

DaqResult DdsDaq::start(std::uint64_t run_id, const twin::TwinParams&, const std::atomic<bool>& cancel) {
  cancel_ = &cancel;
  run_id_ = run_id;
  // A writer can match before its reader: wait until the plant reads our commands and
  // its samples reach us (bounded, interruptible).
  const auto end = std::chrono::steady_clock::now() + std::max(timeout_, std::chrono::milliseconds(5000));
  while (cmd_.matched() < 1 || smp_.matched() < 1) {
    if (cancel.load()) return DaqResult::kCancelled;
    if (std::chrono::steady_clock::now() > end) return DaqResult::kTimeout;
    std::this_thread::sleep_for(std::chrono::milliseconds(5));
  }
  out_.run_id(run_id);
  out_.k(0);
  out_.u(0.0);
  out_.start(true);
  k_ = 0;
  try {
    if (!cmd_.write(out_)) return DaqResult::kError;
  } catch (...) {
    return DaqResult::kError;
  }
  return await(0);
}

DaqResult DdsDaq::await(std::uint64_t k) noexcept {
  try {
    const auto end = std::chrono::steady_clock::now() + timeout_;
    while (std::chrono::steady_clock::now() < end) {
      if (cancel_ && cancel_->load(std::memory_order_relaxed)) return DaqResult::kCancelled;
      if (!smp_.take(in_, std::chrono::microseconds(20000))) continue;
      if (in_.run_id() == run_id_ && in_.k() == k) {
        y_ = in_.y();
        return DaqResult::kOk;
      }
    }
    return DaqResult::kTimeout;
  } catch (...) {
    return DaqResult::kError;
  }
}

DaqResult DdsDaq::read(double& y) noexcept {
  y = y_;
  return DaqResult::kOk;
}

DaqResult DdsDaq::write(double u) noexcept {
  out_.k(k_);
  out_.u(u);
  out_.start(false);
  try {
    if (!cmd_.write(out_)) return DaqResult::kError;
  } catch (...) {
    return DaqResult::kError;
  }
  ++k_;
  return await(k_);
}

void DdsDaq::safe(double u) noexcept {
  out_.k(k_);
  out_.u(u);
  out_.start(false);
  try {
    (void)cmd_.write(out_);
  } catch (...) {
  }
}

}  // namespace nanomrac::loop
