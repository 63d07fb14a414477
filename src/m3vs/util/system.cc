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

namespace m3vs {

int HardwareThreads() { return std::max(1u, std::thread::hardware_concurrency()); }

int SetNumThreads(int n) {
  at::set_num_threads(n > 0 ? n : HardwareThreads());
  return at::get_num_threads();
}

bool ReuseFreedMemory() {
  const char* mode = std::getenv("M3VS_MALLOC");
  if (mode && std::strcmp(mode, "system") == 0) return false;
#if defined(__GLIBC__)
  // Serve every block from the heap (mmap'd blocks are unmapped on free) and never trim it.
  return mallopt(M_MMAP_MAX, 0) == 1 && mallopt(M_TRIM_THRESHOLD, 1 << 30) == 1 &&
         mallopt(M_TOP_PAD, 64 << 20) == 1;
#else
  return false;
#endif
}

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
