// Process-level facts and knobs: threads, peak memory, timers.
#pragma once

#include <chrono>
#include <cstdint>
#include <functional>

namespace m3vs {

// Sets LibTorch's intra-op threads (Debian's LibTorch starts with one); n <= 0 means every core.
// Returns the number in effect.
int SetNumThreads(int n);
int HardwareThreads();

// How large freed CPU blocks are kept. Tensors of the same sizes are allocated every step; with
// the system allocator each large one is a fresh mmap whose pages fault in on first touch (about
// 1.2 s/GiB on a VM).
enum class MemoryMode {
  kCache,   // CachingCpuAllocator (util/cpu_allocator.h): reuse, resident memory near live peak
  kHeap,    // glibc: no mmap, no trimming; reuse, but the heap fragments (up to 2x live)
  kSystem,  // the system allocator unchanged
};
const char* ToString(MemoryMode mode);

// Applies M3VS_MALLOC=cache|heap|system (default cache; an unknown value warns and uses cache).
// In cache mode M3VS_ALLOC_TRACE=<file> writes the allocation trace (CpuAllocatorOptions).
// Call once at startup, before large allocations. Returns the mode in effect: kSystem where the
// chosen one is unsupported (kHeap needs glibc).
MemoryMode ReuseFreedMemory();
// The mode the last ReuseFreedMemory() put in effect (kSystem before any call).
MemoryMode CurrentMemoryMode();

// Peak resident set size of this process in bytes (VmHWM from /proc/self/status), 0 if unknown.
int64_t PeakRssBytes();
// Resets the peak (writes "5" to /proc/self/clear_refs); returns false where unsupported.
bool ResetPeakRss();

// Runs body(i) for i in [begin, end) on up to `threads` std::threads (<= 0: every core), in
// contiguous chunks. Exceptions from body are rethrown on the calling thread.
void ParallelFor(int64_t begin,
                 int64_t end,
                 const std::function<void(int64_t)>& body,
                 int threads = 0);

class Timer {
 public:
  Timer() : start_(std::chrono::steady_clock::now()) {}
  void Restart() { start_ = std::chrono::steady_clock::now(); }
  double Seconds() const {
    return std::chrono::duration<double>(std::chrono::steady_clock::now() - start_).count();
  }

 private:
  std::chrono::steady_clock::time_point start_;
};

}  // namespace m3vs
