#pragma once
// Heap-allocation counter for tests: interposes malloc/calloc/realloc in any binary that
// links nanomrac_alloc_counter (so operator new and Eigen's allocations are both seen).
// Counting is per thread and only while a ScopedAllocCount is alive.

#include <cstddef>

namespace nanomrac::testing {

class ScopedAllocCount {
 public:
  ScopedAllocCount();
  ~ScopedAllocCount();
  ScopedAllocCount(const ScopedAllocCount&) = delete;
  ScopedAllocCount& operator=(const ScopedAllocCount&) = delete;
  /// Allocations made on this thread since construction.
  [[nodiscard]] std::size_t count() const;

 private:
  std::size_t start_;
};

}  // namespace nanomrac::testing
