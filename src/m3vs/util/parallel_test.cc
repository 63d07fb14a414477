#include "m3vs/util/parallel.h"

#include <gtest/gtest.h>

#include <atomic>
#include <mutex>
#include <set>
#include <thread>
#include <vector>

#include "m3vs/util/errors.h"

namespace m3vs {
namespace {

TEST(ParallelForDynamic, VisitsEveryIndexOnce) {
  for (const int threads : {0, 1, 3, 64}) {
    for (const int64_t n : {0, 1, 5, 1000}) {
      std::vector<std::atomic<int>> hits(static_cast<size_t>(n));
      ParallelForDynamic(n, threads, [&](int64_t i) { hits[i]++; });
      for (int64_t i = 0; i < n; ++i) {
        EXPECT_EQ(hits[i].load(), 1) << "threads " << threads << " n " << n << " i " << i;
      }
    }
  }
}

TEST(ParallelForDynamic, OneThreadRunsInOrderOnTheCaller) {
  std::vector<int64_t> order;
  const auto caller = std::this_thread::get_id();
  bool same_thread = true;
  ParallelForDynamic(6, 1, [&](int64_t i) {
    order.push_back(i);
    same_thread = same_thread && std::this_thread::get_id() == caller;
  });
  EXPECT_EQ(order, (std::vector<int64_t>{0, 1, 2, 3, 4, 5}));
  EXPECT_TRUE(same_thread);
}

TEST(ParallelForDynamic, UsesAtMostTheThreadsAskedFor) {
  std::mutex m;
  std::set<std::thread::id> ids;
  ParallelForDynamic(200, 3, [&](int64_t) {
    std::lock_guard<std::mutex> lock(m);
    ids.insert(std::this_thread::get_id());
  });
  EXPECT_GE(ids.size(), 1u);
  EXPECT_LE(ids.size(), 3u);
}

TEST(ParallelForDynamic, RethrowsTheBodysExceptionOnTheCaller) {
  for (const int threads : {1, 4}) {
    std::atomic<int> calls{0};
    try {
      ParallelForDynamic(100, threads, [&](int64_t i) {
        ++calls;
        if (i == 7) throw DataError("item 7 is bad");
      });
      FAIL() << "no throw with " << threads << " threads";
    } catch (const DataError& e) {
      EXPECT_NE(std::string(e.what()).find("item 7 is bad"), std::string::npos);
    }
    // Inline, nothing after the failing index runs (with threads, others may be in flight).
    if (threads == 1) {
      EXPECT_EQ(calls.load(), 8);
    }
  }
}

}  // namespace
}  // namespace m3vs
