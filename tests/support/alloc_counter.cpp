#include "support/alloc_counter.hpp"

#include <cstddef>

// Interpose the C allocator (glibc exports the real one as __libc_*), so that every heap
// allocation is seen: operator new, std containers and Eigen's aligned_malloc all end
// in malloc/calloc/realloc. Counting is per thread, only inside a ScopedAllocCount.
extern "C" {
void* __libc_malloc(std::size_t);
void* __libc_calloc(std::size_t, std::size_t);
void* __libc_realloc(void*, std::size_t);
void __libc_free(void*);
}

namespace {
thread_local std::size_t g_allocs = 0;
thread_local int g_active = 0;
inline void note() noexcept {
  if (g_active > 0) ++g_allocs;
}
}  // namespace

extern "C" {
void* malloc(std::size_t n) {
  note();
  return __libc_malloc(n);
}
void* calloc(std::size_t n, std::size_t m) {
  note();
  return __libc_calloc(n, m);
}
void* realloc(void* p, std::size_t n) {
  note();
  return __libc_realloc(p, n);
}
void free(void* p) { __libc_free(p); }
}

namespace nanomrac::testing {
ScopedAllocCount::ScopedAllocCount() : start_(g_allocs) { ++g_active; }
ScopedAllocCount::~ScopedAllocCount() { --g_active; }
std::size_t ScopedAllocCount::count() const { return g_allocs - start_; }
}  // namespace nanomrac::testing
