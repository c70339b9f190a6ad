#include "daq.hpp"

#include <algorithm>
#include <thread>

namespace nanomrac::loop {

DdsDaq::DdsDaq(dds::Participant& p, std::chrono::milliseconds timeout)
    : cmd_(p, dds::topics::kDaqCommand), smp_(p, dds::topics::kDaqSample, this), timeout_(timeout) {
  for (int a = 0; a < twin::kMaxStageAxes; ++a) ch_[a] = Channel(this, a);
}

DdsDaq::~DdsDaq() { smp_.get()->set_listener(nullptr); }

void DdsDaq::on_data_available(eprosima::fastdds::dds::DataReader*) {
  eprosima::fastdds::dds::SampleInfo info;
  while (smp_.take(in_, info)) {
    if (in_.run_id() != run_id_.load(std::memory_order_acquire)) continue;
    // The plant that answered the run's start owns the run: samples from any other
    // writer (a second plant, a forger) are ignored and counted.
    const std::string writer = dds::writer_id(info);
    if (plant_.empty() && in_.k() == 0) plant_ = writer;
    if (writer != plant_) {
      foreign_.fetch_add(1, std::memory_order_relaxed);
      continue;
    }
    ready_y_[0].store(in_.y(), std::memory_order_relaxed);
    for (int a = 1; a < twin::kMaxStageAxes; ++a) ready_y_[a].store(in_.y_more()[a - 1], std::memory_order_relaxed);
    ready_height_.store(in_.height(), std::memory_order_relaxed);
    ready_k_.store(in_.k(), std::memory_order_release);
  }
}

DaqResult DdsDaq::start(std::uint64_t run_id, const twin::TwinParams& p, const std::atomic<bool>& cancel) {
  axes_ = 1;
  twin_[0] = p;
  return begin(run_id, cancel);
}

DaqResult DdsDaq::start_stage(std::uint64_t run_id, const twin::StageParams& p, const std::atomic<bool>& cancel) {
  axes_ = p.axes;
  for (int a = 0; a < p.axes; ++a) twin_[a] = p.axis[a];
  return begin(run_id, cancel);
}

DaqResult DdsDaq::begin(std::uint64_t run_id, const std::atomic<bool>& cancel) {
  held_ = {};
  cancel_ = &cancel;
  ready_k_.store(UINT64_MAX);
  plant_.clear();
  run_id_.store(run_id);
  // A writer can match before its reader: wait until the plant reads our commands and
  // its samples reach us (bounded, interruptible). The start's answer gets the same
  // bound: the plant answers once it has the run's announcement, which comes on other
  // topics whose matching (through a discovery server, on a loaded host) may lag.
  const auto start_timeout = std::max(timeout_, std::chrono::milliseconds(5000));
  const auto end = std::chrono::steady_clock::now() + start_timeout;
  while (cmd_.matched() < 1 || smp_.matched() < 1) {
    if (cancel.load()) return DaqResult::kCancelled;
    if (std::chrono::steady_clock::now() > end) return DaqResult::kTimeout;
    std::this_thread::sleep_for(std::chrono::milliseconds(5));
  }
  out_.run_id(run_id);
  out_.k(0);
  out_.u(0.0);
  out_.u_more({});
  out_.start(true);
  k_ = 0;
  try {
    if (!cmd_.write(out_)) return DaqResult::kError;
  } catch (...) {
    return DaqResult::kError;
  }
  const auto left = std::chrono::duration_cast<std::chrono::milliseconds>(end - std::chrono::steady_clock::now());
  return await(0, std::max(left, timeout_));
}

DaqResult DdsDaq::await(std::uint64_t k, std::chrono::milliseconds timeout) noexcept {
  try {
    const auto start = std::chrono::steady_clock::now();
    const auto end = start + timeout;
    const auto spin_end = start + std::chrono::microseconds(kSpinUs);
    auto resend = start + std::chrono::microseconds(kResendUs);
    for (auto now = start; now < end; now = std::chrono::steady_clock::now()) {
      if (ready_k_.load(std::memory_order_acquire) == k) {
        for (int a = 0; a < axes_; ++a) fetched_y_[a] = ready_y_[a].load(std::memory_order_relaxed);
        fetched_height_ = ready_height_.load(std::memory_order_relaxed);
        return DaqResult::kOk;
      }
      if (cancel_ && cancel_->load(std::memory_order_relaxed)) return DaqResult::kCancelled;
      if (now >= resend) {
        // Best-effort transport: the command or its answer was lost. The plant answers a
        // repeated command again without stepping the twin (idempotent by k).
        (void)cmd_.write(out_);
        ++resends_;
        resend = now + std::chrono::microseconds(kResendUs);
      }
      // The plant answers within tens of microseconds: poll, yielding the CPU, then sleep.
      if (now < spin_end) std::this_thread::yield();
      else std::this_thread::sleep_for(std::chrono::microseconds(20));
    }
    return DaqResult::kTimeout;
  } catch (...) {
    return DaqResult::kError;
  }
}

DaqResult DdsDaq::read_axis(int a, double& y) noexcept {
  if (a == 0) {  // the sample instant: every channel's of it
    y_ = fetched_y_;
    height_ = fetched_height_;
  }
  y = y_[a];
  return DaqResult::kOk;
}

DaqResult DdsDaq::write_axis(int a, double u) noexcept {
  held_[a] = twin::dac_held(twin_[a], u);
  if (a == 0) out_.u(u);
  else out_.u_more()[a - 1] = u;
  if (a != axes_ - 1) return DaqResult::kOk;  // every axis's DAC goes out at once, after the last
  out_.k(k_);
  out_.start(false);
  try {
    if (!cmd_.write(out_)) return DaqResult::kError;
  } catch (...) {
    return DaqResult::kError;
  }
  ++k_;
  return await(k_, timeout_);
}

void DdsDaq::safe(double u) noexcept {
  // Every channel to the safe output.
  out_.k(k_);
  out_.u(u);
  for (double& v : out_.u_more()) v = u;
  out_.start(false);
  try {
    (void)cmd_.write(out_);
  } catch (...) {
  }
}

}  // namespace nanomrac::loop
