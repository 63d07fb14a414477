#include "m3vs/util/system.h"

#include <ATen/Parallel.h>

#if defined(__GLIBC__)
#include <malloc.h>
#endif

#include <algorithm>
#include <cstdlib>
#include <cstring>
#include <exception>
#include <fstream>
#include <mutex>
#include <string>
#include <thread>
#include <vector>

#include "m3vs/util/cpu_allocator.h"
#include "m3vs/util/logging.h"

namespace m3vs {

int HardwareThreads() { return std::max(1u, std::thread::hardware_concurrency()); }

int SetNumThreads(int n) {
  at::set_num_threads(n > 0 ? n : HardwareThreads());
  return at::get_num_threads();
}

namespace {
MemoryMode g_memory_mode = MemoryMode::kSystem;
}  // namespace

const char* ToString(MemoryMode mode) {
  switch (mode) {
    case MemoryMode::kCache:
      return "cache";
    case MemoryMode::kHeap:
      return "heap";
    case MemoryMode::kSystem:
      return "system";
  }
  return "?";
}

MemoryMode ReuseFreedMemory() {
  MemoryMode want = MemoryMode::kCache;
  if (const char* env = std::getenv("M3VS_MALLOC"); env && *env) {
    const std::string v = env;
    if (v == "heap") {
      want = MemoryMode::kHeap;
    } else if (v == "system") {
      want = MemoryMode::kSystem;
    } else if (v != "cache") {
      LogWarning("M3VS_MALLOC=" + v + " is not cache, heap or system; using cache");
    }
  }
  if (want == MemoryMode::kCache) {
    CpuAllocatorOptions options;
    if (const char* trace = std::getenv("M3VS_ALLOC_TRACE"); trace && *trace) {
      options.trace_path = trace;
    }
    InstallCachingCpuAllocator(options);
  } else if (want == MemoryMode::kHeap) {
#if defined(__GLIBC__)
    // Serve every block from the heap (mmap'd blocks are unmapped on free) and never trim it.
    const bool ok = mallopt(M_MMAP_MAX, 0) == 1 && mallopt(M_TRIM_THRESHOLD, 1 << 30) == 1 &&
                    mallopt(M_TOP_PAD, 64 << 20) == 1;
    if (!ok) want = MemoryMode::kSystem;
#else
    want = MemoryMode::kSystem;
#endif
  }
  g_memory_mode = want;
  return want;
}

MemoryMode CurrentMemoryMode() { return g_memory_mode; }

int64_t PeakRssBytes() {
  std::ifstream in("/proc/self/status");
  std::string key;
  while (in >> key) {
    if (key == "VmHWM:") {
      int64_t kb = 0;
      in >> kb;
      return kb * 1024;
    }
    std::getline(in, key);
  }
  return 0;
}

bool ResetPeakRss() {
  std::ofstream out("/proc/self/clear_refs");
  if (!out) return false;
  out << "5";
  return static_cast<bool>(out.flush());
}

void ParallelFor(int64_t begin,
                 int64_t end,
                 const std::function<void(int64_t)>& body,
                 int threads) {
  const int64_t n = end - begin;
  if (n <= 0) return;
  const int64_t t = std::min<int64_t>(n, threads > 0 ? threads : HardwareThreads());
  if (t <= 1) {
    for (int64_t i = begin; i < end; ++i) body(i);
    return;
  }
  std::exception_ptr error;
  std::mutex error_mutex;
  std::vector<std::thread> pool;
  for (int64_t k = 0; k < t; ++k) {
    const int64_t lo = begin + n * k / t, hi = begin + n * (k + 1) / t;
    pool.emplace_back([&, lo, hi] {
      try {
        for (int64_t i = lo; i < hi; ++i) body(i);
      } catch (...) {
        std::lock_guard<std::mutex> lock(error_mutex);
        if (!error) error = std::current_exception();
      }
    });
  }
  for (auto& th : pool) th.join();
  if (error) std::rethrow_exception(error);
}

}  // namespace m3vs
