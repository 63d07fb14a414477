#include "m3vs/util/cpu_allocator.h"

#include <ATen/Functions.h>
#include <gtest/gtest.h>
#include <sys/resource.h>

#include <cstdint>
#include <cstdlib>
#include <cstring>
#include <random>
#include <thread>
#include <vector>

#include "m3vs/util/errors.h"
#include "m3vs/util/file_utils.h"
#include "m3vs/util/system.h"

#include "tests/testing.h"

namespace m3vs {
namespace {

constexpr size_t kMiB = size_t{1} << 20;

long MinorFaults() {
  rusage u{};
  getrusage(RUSAGE_SELF, &u);
  return u.ru_minflt;
}

void Touch(void* p, size_t bytes) {
  auto* c = static_cast<volatile char*>(p);
  for (size_t i = 0; i < bytes; i += 4096) c[i] = 1;
}

// Exact segments (no spare tail), so the block arithmetic below is plain.
CpuAllocatorOptions ExactSegments() {
  CpuAllocatorOptions o;
  o.segment_bytes = 0;
  return o;
}

TEST(CpuAllocator, ReusesAFreedBlockWithoutPageFaults) {
  CachingCpuAllocator a(ExactSegments());
  constexpr size_t kBytes = 256 * kMiB;
  void* first = nullptr;
  long first_faults = MinorFaults();
  {
    auto d = a.allocate(kBytes);
    first = d.get();
    Touch(first, kBytes);
  }
  first_faults = MinorFaults() - first_faults;
  const long before = MinorFaults();
  auto d = a.allocate(kBytes - 4096);  // rounds to the same 2 MiB multiple
  EXPECT_EQ(d.get(), first);
  Touch(d.get(), kBytes - 4096);
  // A fresh mapping would fault every page in again (65536 of 4 KiB, 128 of 2 MiB).
  EXPECT_LT((MinorFaults() - before) * 10, first_faults);
  const auto s = a.Stats();
  EXPECT_EQ(s.hits, 1);
  EXPECT_EQ(s.misses, 1);
  EXPECT_EQ(s.live_bytes, static_cast<int64_t>(kBytes));
  EXPECT_EQ(s.mapped_bytes, static_cast<int64_t>(kBytes));
  EXPECT_EQ(reinterpret_cast<uintptr_t>(d.get()) % (2 * kMiB), 0u);
}

// A free block serves smaller requests from its front; freed neighbours merge again.
TEST(CpuAllocator, SplitsAndMergesFreeBlocks) {
  CachingCpuAllocator a(ExactSegments());
  auto* base = static_cast<char*>(a.allocate(100 * kMiB).get());  // freed at once
  auto d40 = a.allocate(40 * kMiB);
  auto d60 = a.allocate(60 * kMiB);
  EXPECT_EQ(d40.get(), base);
  EXPECT_EQ(d60.get(), base + 40 * kMiB);
  EXPECT_EQ(a.Stats().misses, 1);
  d40.clear();
  auto d20 = a.allocate(20 * kMiB);  // the 40 MiB hole, not a new segment
  EXPECT_EQ(d20.get(), base);
  d20.clear();
  d60.clear();  // 20 + 20 + 60 merge back into one block of 100
  auto d100 = a.allocate(100 * kMiB);
  EXPECT_EQ(d100.get(), base);
  auto d10 = a.allocate(10 * kMiB);  // nothing free: a second segment
  const auto s = a.Stats();
  EXPECT_EQ(s.hits, 4);
  EXPECT_EQ(s.misses, 2);
  EXPECT_EQ(s.live_bytes, static_cast<int64_t>(110 * kMiB));
  EXPECT_EQ(s.mapped_bytes, static_cast<int64_t>(110 * kMiB));
  EXPECT_EQ(s.peak_live_bytes, static_cast<int64_t>(110 * kMiB));
}

// First fit, oldest segment first: a request goes to the earliest hole that holds it, not the
// smallest (best fit would take the 4 MiB segment here).
TEST(CpuAllocator, FirstFitTakesTheOldestSegmentFirst) {
  CachingCpuAllocator a(ExactSegments());
  auto old8 = a.allocate(8 * kMiB);
  auto new4 = a.allocate(4 * kMiB);
  auto* old_base = static_cast<char*>(old8.get());
  old8.clear();
  new4.clear();
  auto d2 = a.allocate(2 * kMiB);
  EXPECT_EQ(d2.get(), old_base);
  auto d2b = a.allocate(2 * kMiB);  // the next 2 MiB of the same hole
  EXPECT_EQ(d2b.get(), old_base + 2 * kMiB);
  auto d6 = a.allocate(6 * kMiB);  // 4 MiB left in the old segment: the new one is too small
  EXPECT_EQ(a.Stats().misses, 3);
  EXPECT_EQ(a.Stats().hits, 2);
}

TEST(CpuAllocator, SegmentsServeLaterRequestsAndBoundTheCache) {
  CachingCpuAllocator a;  // 512 MiB segments
  auto x = a.allocate(3 * kMiB);
  auto y = a.allocate(5 * kMiB);  // from the first segment's tail
  EXPECT_EQ(static_cast<char*>(y.get()), static_cast<char*>(x.get()) + 4 * kMiB);
  EXPECT_EQ(a.Stats().mapped_bytes, static_cast<int64_t>(512 * kMiB));
  EXPECT_EQ(a.Stats().misses, 1);

  CpuAllocatorOptions o = ExactSegments();
  o.max_cached_bytes = 64 * kMiB;
  CachingCpuAllocator b(o);
  {
    auto p = b.allocate(48 * kMiB);
    auto q = b.allocate(48 * kMiB);
  }
  auto s = b.Stats();  // 96 MiB free > 64: the segment freed first went back
  EXPECT_EQ(s.mapped_bytes, static_cast<int64_t>(48 * kMiB));
  EXPECT_EQ(s.unmapped, 1);
  EXPECT_EQ(s.peak_mapped_bytes, static_cast<int64_t>(96 * kMiB));
  b.EmptyCache();
  EXPECT_EQ(b.Stats().mapped_bytes, 0);
}

TEST(CpuAllocator, SmallBlocksAndTheRawInterface) {
  CachingCpuAllocator a;
  auto small = a.allocate(100);
  EXPECT_EQ(reinterpret_cast<uintptr_t>(small.get()) % 64, 0u);
  EXPECT_EQ(a.Stats().live_bytes, 0);  // small blocks are malloc's
  // ...freed straight to free(), not through the shared deleter's lookups; cached blocks need it.
  EXPECT_NE(small.get_deleter(), a.raw_deleter());
  EXPECT_EQ(a.allocate(2 * kMiB).get_deleter(), a.raw_deleter());
  EXPECT_EQ(a.allocate(0).get(), nullptr);
  // ideep allocates oneDNN scratch memory this way.
  void* raw = a.raw_allocate(3 * kMiB);
  std::memset(raw, 7, 3 * kMiB);
  EXPECT_EQ(a.Stats().live_bytes, static_cast<int64_t>(4 * kMiB));
  a.raw_deallocate(raw);
  EXPECT_EQ(a.Stats().live_bytes, 0);
  EXPECT_EQ(a.Stats().mapped_bytes, a.options().segment_bytes);
  void* copy_src = a.raw_allocate(16);
  std::memset(copy_src, 3, 16);
  char dst[16] = {};
  a.copy_data(dst, copy_src, 16);
  EXPECT_EQ(dst[15], 3);
  a.raw_deallocate(copy_src);
  EXPECT_THROW(CachingCpuAllocator(CpuAllocatorOptions{0, 0, -1}), InvalidArgument);
}

// Two threads allocate, fill and free blocks of random sizes: no block is handed out twice.
TEST(CpuAllocator, ConcurrentUseKeepsBlocksDistinct) {
  CachingCpuAllocator a;
  auto work = [&a](int seed) {
    std::mt19937 rng(seed);
    std::vector<c10::DataPtr> held;
    std::vector<std::pair<size_t, uint8_t>> tag;
    for (int i = 0; i < 200; ++i) {
      const size_t bytes = (rng() % 8 + 1) * kMiB / 2 + rng() % 4096;
      const auto v = static_cast<uint8_t>(seed * 50 + i);
      held.push_back(a.allocate(bytes));
      std::memset(held.back().get(), v, bytes);
      tag.emplace_back(bytes, v);
      if (held.size() > 4) {
        const size_t k = rng() % held.size();
        const auto* c = static_cast<const uint8_t*>(held[k].get());
        for (size_t j = 0; j < tag[k].first; j += 997) {
          if (c[j] != tag[k].second) return false;
        }
        held.erase(held.begin() + static_cast<std::ptrdiff_t>(k));
        tag.erase(tag.begin() + static_cast<std::ptrdiff_t>(k));
      }
    }
    return true;
  };
  bool ok1 = false, ok2 = false;
  std::thread t1([&] { ok1 = work(1); });
  std::thread t2([&] { ok2 = work(2); });
  t1.join();
  t2.join();
  EXPECT_TRUE(ok1);
  EXPECT_TRUE(ok2);
  const auto s = a.Stats();
  EXPECT_EQ(s.live_bytes, 0);
  EXPECT_GT(s.hits, 0);
  EXPECT_LE(s.peak_live_bytes, s.peak_mapped_bytes);
}

TEST(CpuAllocator, InstalledItServesLibTorchTensors) {
  if (const char* m = std::getenv("M3VS_MALLOC"); m && std::strcmp(m, "cache") != 0) {
    GTEST_SKIP() << "M3VS_MALLOC=" << m;
  }
  EXPECT_EQ(ReuseFreedMemory(), MemoryMode::kCache);
  EXPECT_EQ(CurrentMemoryMode(), MemoryMode::kCache);
  CachingCpuAllocator* a = InstalledCpuAllocator();
  ASSERT_NE(a, nullptr);
  EXPECT_TRUE(InstallCachingCpuAllocator());  // same options: fine
  EXPECT_FALSE(InstallCachingCpuAllocator(CpuAllocatorOptions{4 * kMiB, 0, -1}));
  const int64_t live = a->Stats().live_bytes;
  {
    auto t = at::ones({16, 1 << 20});  // 64 MiB of float
    EXPECT_EQ(a->Stats().live_bytes, live + static_cast<int64_t>(64 * kMiB));
    EXPECT_FLOAT_EQ(t.sum().item<float>(), 16.0f * (1 << 20));
  }
  EXPECT_EQ(a->Stats().live_bytes, live);
}

// The trace records every large block, and tools/alloc_replay.py, replaying it, reproduces the
// allocator's mapped peak under first fit. The pattern is one where best fit maps more: holes of
// 12 and 10 MiB, then 6 + 6 + 10 MiB (best fit puts the first 6 into the 10 MiB hole).
TEST(CpuAllocator, TraceReplaysToTheSameMappedPeak) {
  const auto dir = testing::CreateTestDir();
  CpuAllocatorOptions o = ExactSegments();
  o.trace_path = (dir / "trace.txt").string();
  {
    CachingCpuAllocator a(o);
    a.allocate(12 * kMiB);  // freed at once: two free segments
    auto keep = a.allocate(12 * kMiB);
    a.allocate(10 * kMiB);
    keep.clear();
    auto x = a.allocate(6 * kMiB), y = a.allocate(6 * kMiB), z = a.allocate(10 * kMiB);
    EXPECT_EQ(a.Stats().peak_mapped_bytes, static_cast<int64_t>(22 * kMiB));
    EXPECT_EQ(a.Stats().misses, 2);
  }
  const std::string trace = ReadFileToString(dir / "trace.txt");
  EXPECT_EQ(trace.rfind("A ", 0), 0u) << trace;
  EXPECT_NE(trace.find(" 12582912 miss\n"), std::string::npos) << trace;
  EXPECT_NE(trace.find(" 6291456 hit\n"), std::string::npos) << trace;
  EXPECT_NE(trace.find("F "), std::string::npos) << trace;
  o.trace_path = (dir / "no-such-dir" / "trace.txt").string();
  EXPECT_THROW(CachingCpuAllocator{o}, IoError);

  if (std::system("/usr/bin/python3 -c pass >/dev/null 2>&1") != 0) {
    GTEST_SKIP() << "no /usr/bin/python3 for tools/alloc_replay.py";
  }
  const auto json = dir / "replay.json";
  const std::string cmd =
      "/usr/bin/python3 -B " + (testing::SourceDir() / "tools" / "alloc_replay.py").string() + " " +
      (dir / "trace.txt").string() + " --segment-mib 0 --json " + json.string() + " >/dev/null";
  ASSERT_EQ(std::system(cmd.c_str()), 0) << cmd;
  const std::string out = ReadFileToString(json);
  EXPECT_NE(out.find("\"peak_live_bytes\": 23068672"), std::string::npos) << out;  // 12 + 10
  const auto peak_of = [&out](const std::string& rule) {
    const size_t at = out.find("\"" + rule + "\"");
    const size_t key = out.find("\"peak_mapped_bytes\": ", at);
    return at == std::string::npos ? -1 : std::stoll(out.substr(key + 21));
  };
  EXPECT_EQ(peak_of("first-fit"), static_cast<int64_t>(22 * kMiB));
  EXPECT_EQ(peak_of("best-fit"), static_cast<int64_t>(32 * kMiB));
}

// M3VS_MALLOC=heap keeps freed blocks in glibc's heap: a 64 MiB block (above glibc's largest
// mmap threshold, so by default it is unmapped on free) comes back without page faults.
TEST(MemoryMode, HeapModeReusesFreedBlocksWithoutPageFaults) {
  if (const char* m = std::getenv("M3VS_MALLOC"); m && std::strcmp(m, "heap") != 0) {
    GTEST_SKIP() << "M3VS_MALLOC=" << m;
  }
#if !defined(__GLIBC__)
  GTEST_SKIP() << "heap mode needs glibc";
#endif
#if defined(__SANITIZE_ADDRESS__)  // GCC
  GTEST_SKIP() << "AddressSanitizer's malloc replaces glibc's: mallopt has no effect";
#elif defined(__has_feature)  // clang 14 (the fuzz build, make test-asan-core)
#if __has_feature(address_sanitizer)
  GTEST_SKIP() << "AddressSanitizer's malloc replaces glibc's: mallopt has no effect";
#endif
#endif
  setenv("M3VS_MALLOC", "heap", 1);
  const MemoryMode mode = ReuseFreedMemory();
  unsetenv("M3VS_MALLOC");
  ASSERT_EQ(mode, MemoryMode::kHeap);
  EXPECT_EQ(CurrentMemoryMode(), MemoryMode::kHeap);
  constexpr size_t kBytes = 64 * kMiB;
  void* first = std::malloc(kBytes);
  ASSERT_NE(first, nullptr);
  Touch(first, kBytes);
  std::free(first);
  const long before = MinorFaults();
  void* again = std::malloc(kBytes);
  ASSERT_NE(again, nullptr);
  Touch(again, kBytes);
  const long faults = MinorFaults() - before;
  std::free(again);
  EXPECT_LT(faults, static_cast<long>(kBytes / 4096 / 100)) << "the freed block was unmapped";
}

}  // namespace
}  // namespace m3vs
