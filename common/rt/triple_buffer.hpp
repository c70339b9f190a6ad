#pragma once
// Lock-free triple buffer: one writer thread publishes whole values (e.g. a new theta_c),
// one reader thread (the RT thread) takes the newest at a point of its choosing. Neither
// side ever waits; the reader always gets a complete value, never a torn one. The three
// slots and the exchange index live in the object; no allocation.
//
// State byte: bits 0-1 the index of the middle slot, bit 2 set when the middle slot holds
// a value the reader has not taken yet.

#include <array>
#include <atomic>
#include <cstdint>

namespace nanomrac::rt {

template <typename T>
class TripleBuffer {
 public:
  explicit TripleBuffer(const T& initial = T{}) {
    slots_.fill(initial);
  }

  /// Writer: the slot to fill, then publish().
  T& back() noexcept { return slots_[back_]; }
  /// Writer: makes back() visible to the reader (replacing an untaken older value).
  void publish() noexcept {
    const std::uint8_t old = state_.exchange(static_cast<std::uint8_t>(back_ | kFresh), std::memory_order_acq_rel);
    back_ = old & kIndex;
  }
  /// Writer convenience.
  void write(const T& v) noexcept {
    back() = v;
    publish();
  }

  /// Reader: takes the newest published value if there is one. Returns true when front()
  /// changed.
  bool update() noexcept {
    if (!(state_.load(std::memory_order_relaxed) & kFresh)) return false;
    const std::uint8_t old = state_.exchange(front_, std::memory_order_acq_rel);
    front_ = old & kIndex;
    return true;
  }
  /// Reader: the value in force.
  [[nodiscard]] const T& front() const noexcept { return slots_[front_]; }

 private:
  static constexpr std::uint8_t kIndex = 0x3, kFresh = 0x4;
  std::array<T, 3> slots_;
  std::atomic<std::uint8_t> state_{1};  // middle = slot 1, not fresh
  std::uint8_t front_ = 0;              // reader's slot
  std::uint8_t back_ = 2;               // writer's slot
};

}  // namespace nanomrac::rt
