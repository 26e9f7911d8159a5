// Counts every heap allocation of the test executable that includes this header, so that
// "allocates nothing" is a tested property. Include it in exactly one .cpp of a test
// executable (it defines the global allocation functions).
//
// Counting operator new alone would miss Eigen, whose internal buffers come from std::malloc
// (Eigen::internal::aligned_malloc). So this also interposes the C allocator (malloc,
// calloc, realloc, aligned_alloc, memalign, posix_memalign), forwarding to glibc's __libc_*
// entry points: a definition in the executable takes precedence over libc's for every
// caller, shared libraries included. Under AddressSanitizer, which owns the C allocator,
// only operator new is counted.
#pragma once

#include <atomic>
#include <cerrno>
#include <cstddef>
#include <cstdlib>
#include <new>

#if defined(__SANITIZE_ADDRESS__)
#define POLYAK_COUNTS_MALLOC 0
#else
#define POLYAK_COUNTS_MALLOC 1
#endif

namespace {

std::atomic<bool> g_counting{false};
thread_local bool t_counting = false;  // this thread's only (ThreadAllocationCounter)
std::atomic<long> g_allocations{0};

void note_allocation() {
  if (t_counting || g_counting.load(std::memory_order_relaxed)) {
    g_allocations.fetch_add(1, std::memory_order_relaxed);
  }
}

// Counts the heap allocations made while it is alive.
class AllocationCounter {
 public:
  AllocationCounter() {
    g_allocations = 0;
    g_counting = true;
  }
  ~AllocationCounter() { g_counting = false; }
  long count() const { return g_allocations.load(); }
};

// Counts the heap allocations the calling thread makes while it is alive; other threads'
// are not counted (for code that hands work to a thread that may allocate).
class ThreadAllocationCounter {
 public:
  ThreadAllocationCounter() {
    g_allocations = 0;
    t_counting = true;
  }
  ~ThreadAllocationCounter() { t_counting = false; }
  long count() const { return g_allocations.load(); }
};

}  // namespace

#if POLYAK_COUNTS_MALLOC
extern "C" {
void* __libc_malloc(std::size_t size);
void* __libc_calloc(std::size_t count, std::size_t size);
void* __libc_realloc(void* p, std::size_t size);
void* __libc_memalign(std::size_t alignment, std::size_t size);
void __libc_free(void* p);

void* malloc(std::size_t size) noexcept {
  note_allocation();
  return __libc_malloc(size);
}
void* calloc(std::size_t count, std::size_t size) noexcept {
  note_allocation();
  return __libc_calloc(count, size);
}
void* realloc(void* p, std::size_t size) noexcept {
  note_allocation();
  return __libc_realloc(p, size);
}
void* aligned_alloc(std::size_t alignment, std::size_t size) noexcept {
  note_allocation();
  return __libc_memalign(alignment, size);
}
void* memalign(std::size_t alignment, std::size_t size) noexcept {
  note_allocation();
  return __libc_memalign(alignment, size);
}
int posix_memalign(void** out, std::size_t alignment, std::size_t size) noexcept {
  note_allocation();
  void* p = __libc_memalign(alignment, size);
  if (p == nullptr) return ENOMEM;
  *out = p;
  return 0;
}
void free(void* p) noexcept { __libc_free(p); }
}  // extern "C"
#endif  // POLYAK_COUNTS_MALLOC

// Replaceable global allocation functions: the counting that works under every build.
void* operator new(std::size_t size) {
  note_allocation();
  if (void* p = std::malloc(size == 0 ? 1 : size)) return p;
  throw std::bad_alloc();
}
void* operator new[](std::size_t size) { return ::operator new(size); }
void* operator new(std::size_t size, std::align_val_t alignment) {
  note_allocation();
  const auto a = static_cast<std::size_t>(alignment);
  const std::size_t rounded = (size + a - 1) / a * a;  // aligned_alloc wants a multiple
  if (void* p = std::aligned_alloc(a, rounded == 0 ? a : rounded)) return p;
  throw std::bad_alloc();
}
void* operator new[](std::size_t size, std::align_val_t alignment) {
  return ::operator new(size, alignment);
}
// The nothrow forms too (libzmq allocates with them): otherwise they would come from the
// runtime's own operator new and be freed by ours (AddressSanitizer reports the mismatch).
void* operator new(std::size_t size, const std::nothrow_t&) noexcept {
  note_allocation();
  return std::malloc(size == 0 ? 1 : size);
}
void* operator new[](std::size_t size, const std::nothrow_t& tag) noexcept { return ::operator new(size, tag); }
void operator delete(void* p, const std::nothrow_t&) noexcept { std::free(p); }
void operator delete[](void* p, const std::nothrow_t&) noexcept { std::free(p); }
void operator delete(void* p) noexcept { std::free(p); }
void operator delete[](void* p) noexcept { std::free(p); }
void operator delete(void* p, std::size_t) noexcept { std::free(p); }
void operator delete[](void* p, std::size_t) noexcept { std::free(p); }
void operator delete(void* p, std::align_val_t) noexcept { std::free(p); }
void operator delete[](void* p, std::align_val_t) noexcept { std::free(p); }
void operator delete(void* p, std::size_t, std::align_val_t) noexcept { std::free(p); }
void operator delete[](void* p, std::size_t, std::align_val_t) noexcept { std::free(p); }

