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

// Keeps freed memory in the process for reuse instead of returning it to the kernel (glibc: no
// mmap for large blocks, no heap trimming). Tensors of the same sizes are allocated every step;
// with the default allocator each large one is a fresh mmap whose pages fault in on first touch
// (about 1.2 s/GiB on a VM). Peak RSS is unchanged; memory is returned at exit. Call once at
// startup, before large allocations. Returns false where unsupported (non-glibc) or when the
// environment sets M3VS_MALLOC=system.
bool ReuseFreedMemory();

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
