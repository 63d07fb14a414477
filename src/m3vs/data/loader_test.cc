#include "m3vs/data/loader.h"

#include <ATen/Functions.h>
#include <gtest/gtest.h>

#include <atomic>
#include <chrono>
#include <set>
#include <thread>

#include "m3vs/util/errors.h"

#include "tests/testing.h"

namespace m3vs::data {
namespace {

// In-memory samples whose image value is the index; index `fail_at` throws DataError. Get()
// sleeps a varying few hundred microseconds so that workers finish out of order.
class FakeDataset : public MvsDataset {
 public:
  FakeDataset(int64_t n, int64_t fail_at = -1) : n_(n), fail_at_(fail_at) {}
  int64_t size() const override { return n_; }
  std::string Describe(int64_t index) const override { return "fake " + std::to_string(index); }
  MvsSample Get(int64_t index) const override {
    ++calls;
    std::this_thread::sleep_for(std::chrono::microseconds(100 * ((index * 7) % 5)));
    if (index == fail_at_) throw DataError("fake: cannot read sample " + std::to_string(index));
    MvsSample s;
    s.images = at::full({2, 3, 8, 8}, static_cast<float>(index), at::kFloat);
    s.intrinsics = at::eye(3, at::kFloat).repeat({2, 1, 1});
    s.extrinsics = at::eye(4, at::kFloat).repeat({2, 1, 1});
    s.depth_values = MakeDepthValues(1.0, 0.5, 4);
    s.scan = "fake";
    s.ref_view = static_cast<int>(index);
    s.src_views = {0};
    return s;
  }
  mutable std::atomic<int> calls{0};

 private:
  int64_t n_, fail_at_;
};

std::vector<int> Drain(MvsLoader& loader, std::vector<int64_t>* batch_sizes = nullptr) {
  std::vector<int> seen;
  while (std::optional<MvsBatch> b = loader.Next()) {
    if (batch_sizes) batch_sizes->push_back(b->size());
    for (int64_t i = 0; i < b->size(); ++i) {
      EXPECT_EQ(b->images[i][0][0][0][0].item<float>(), b->ref_views[i]);
      seen.push_back(b->ref_views[i]);
    }
  }
  return seen;
}

TEST(Loader, SequentialOrderWithWorkers) {
  auto dataset = std::make_shared<FakeDataset>(23);
  LoaderOptions options;
  options.batch_size = 4;
  options.num_workers = 3;
  options.prefetch = 2;
  MvsLoader loader(dataset, options);
  EXPECT_EQ(loader.num_batches(), 6);
  std::vector<int64_t> sizes;
  const std::vector<int> seen = Drain(loader, &sizes);
  ASSERT_EQ(seen.size(), 23u);
  for (int i = 0; i < 23; ++i) EXPECT_EQ(seen[i], i);
  EXPECT_EQ(sizes, (std::vector<int64_t>{4, 4, 4, 4, 4, 3}));
  EXPECT_FALSE(loader.Next().has_value());  // stays at the end
}

TEST(Loader, ShuffleIsDeterministicPerSeedAndEpoch) {
  auto dataset = std::make_shared<FakeDataset>(30);
  LoaderOptions options;
  options.batch_size = 4;
  options.shuffle = true;
  options.seed = 42;
  options.drop_last = true;
  options.num_workers = 4;
  MvsLoader a(dataset, options), b(dataset, options);
  a.StartEpoch(0);
  b.StartEpoch(0);
  const std::vector<int> sa = Drain(a), sb = Drain(b);
  EXPECT_EQ(sa, sb);
  ASSERT_EQ(sa.size(), 28u);  // 7 full batches
  std::vector<int64_t> expected = EpochOrder(30, true, 42, 0);
  expected.resize(28);
  EXPECT_EQ(std::vector<int64_t>(sa.begin(), sa.end()), expected);
  EXPECT_NE(expected, EpochOrder(30, false, 42, 0)) << "not shuffled";
  // A different epoch gives a different permutation of the same indices.
  a.StartEpoch(1);
  const std::vector<int> s1 = Drain(a);
  EXPECT_NE(s1, sa);
  EXPECT_EQ(std::set<int64_t>(expected.begin(), expected.end()).size(), 28u);
  const std::vector<int64_t> full = EpochOrder(30, true, 42, 1);
  EXPECT_EQ(std::set<int64_t>(full.begin(), full.end()).size(), 30u);  // a permutation
  // No workers: the same sequence, loaded inside Next().
  options.num_workers = 0;
  MvsLoader c(dataset, options);
  EXPECT_EQ(Drain(c), sa);
}

TEST(Loader, WorkerExceptionsReachTheConsumerAtTheirBatch) {
  auto dataset = std::make_shared<FakeDataset>(20, /*fail_at=*/9);
  LoaderOptions options;
  options.batch_size = 4;
  options.num_workers = 3;
  MvsLoader loader(dataset, options);
  EXPECT_TRUE(loader.Next().has_value());  // 0..3
  EXPECT_TRUE(loader.Next().has_value());  // 4..7
  try {
    loader.Next();  // 8..11 contains 9
    FAIL() << "expected DataError";
  } catch (const DataError& e) {
    EXPECT_NE(std::string(e.what()).find("sample 9"), std::string::npos);
  }
  EXPECT_FALSE(loader.Next().has_value());
  loader.StartEpoch(1);  // a new epoch starts cleanly
  EXPECT_TRUE(loader.Next().has_value());
}

TEST(Loader, PrefetchIsBoundedAndEarlyDestructionDoesNotHang) {
  auto dataset = std::make_shared<FakeDataset>(100);
  LoaderOptions options;
  options.batch_size = 2;
  options.num_workers = 2;
  options.prefetch = 3;
  {
    MvsLoader loader(dataset, options);
    ASSERT_TRUE(loader.Next().has_value());
    std::this_thread::sleep_for(std::chrono::milliseconds(50));
    // Workers may take batch b only while b < consumed + prefetch: batches 0..3, 8 samples.
    EXPECT_LE(dataset->calls.load(), 2 * (1 + 3));
  }  // destroyed mid-epoch
  LoaderOptions bad;
  bad.prefetch = 0;
  EXPECT_THROW(MvsLoader(dataset, bad), InvalidArgument);
}

}  // namespace
}  // namespace m3vs::data
