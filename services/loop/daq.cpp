#include "daq.hpp"

#include <spdlog/spdlog.h>

namespace nanomrac::loop {

DdsDaq::DdsDaq(dds::Participant& p, std::chrono::milliseconds timeout)
    : cmd_(p, "nanomrac/daq/command", "daq_writer"), smp_(p, "nanomrac/daq/sample", "daq_reader"), timeout_(timeout) {}

DaqResult DdsDaq::start() {
  // A writer can match before its reader: wait for the plant before the first command.
  if (!cmd_.wait_matched(1, std::chrono::milliseconds(10000))) {
    spdlog::error("mrac-loop: no mrac-plant on this domain after 10 s");
    return DaqResult::kTimeout;
  }
  std::this_thread::sleep_for(std::chrono::milliseconds(200));  // let the plant's writer match our reader
  out_.k(0);
  out_.u(0.0);
  out_.start(true);
  if (!cmd_.write(out_)) return DaqResult::kError;
  k_ = 0;
  return await(0);
}

DaqResult DdsDaq::await(std::uint64_t k) noexcept {
  const auto end = std::chrono::steady_clock::now() + timeout_;
  while (std::chrono::steady_clock::now() < end) {
    if (!smp_.take(in_, std::chrono::microseconds(20000))) continue;
    if (in_.k() == k) {
      y_ = in_.y();
      return DaqResult::kOk;
    }
  }
  return DaqResult::kTimeout;
}

DaqResult DdsDaq::read(double& y) noexcept {
  y = y_;
  return DaqResult::kOk;
}

DaqResult DdsDaq::write(double u) noexcept {
  out_.k(k_);
  out_.u(u);
  out_.start(false);
  if (!cmd_.write(out_)) return DaqResult::kError;
  ++k_;
  return await(k_);
}

void DdsDaq::safe(double u) noexcept {
  out_.k(k_);
  out_.u(u);
  out_.start(false);
  (void)cmd_.write(out_);
}

}  // namespace nanomrac::loop
