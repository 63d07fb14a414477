#include <ATen/Functions.h>
#include <gtest/gtest.h>

#include <atomic>
#include <cmath>
#include <cstdlib>
#include <cstring>
#include <fstream>

#include "m3vs/util/config_values.h"
#include "m3vs/util/errors.h"
#include "m3vs/util/file_utils.h"
#include "m3vs/util/metrics.h"
#include "m3vs/util/progress.h"
#include "m3vs/util/system.h"
#include "m3vs/util/tensor_checks.h"

#include "tests/testing.h"

namespace m3vs {
namespace {

namespace fs = std::filesystem;

// "Within t" includes t itself (MVSNet TF's <=, 1 - MVSNet_pytorch's thres_error); NaN never.
TEST(Metrics, WithinThresholdIncludesTheBoundary) {
  EXPECT_TRUE(WithinThreshold(2.0, 2.0));
  EXPECT_TRUE(WithinThreshold(1.999, 2.0));
  EXPECT_FALSE(WithinThreshold(2.001, 2.0));
  EXPECT_FALSE(WithinThreshold(std::nan(""), 2.0));
  const float errors[] = {0.f, 2.f, 4.f, 8.f, 8.5f};
  EXPECT_EQ(CountWithin(errors, 5, 2), 2);
  EXPECT_EQ(CountWithin(errors, 5, 4), 3);
  EXPECT_EQ(CountWithin(errors, 5, 8), 4);
}

TEST(Errors, FormatErrorNamesPathAndLine) {
  FormatError e("/x/cam.txt", 7, "expected 'intrinsic'");
  EXPECT_EQ(std::string(e.what()), "/x/cam.txt:7: expected 'intrinsic'");
  EXPECT_EQ(e.line(), 7);
  auto b = FormatError::AtOffset("/x/a.bin", 12, "truncated");
  EXPECT_EQ(std::string(b.what()), "/x/a.bin (byte 12): truncated");
}

TEST(FileUtils, AtomicWriteLeavesNoPartialFileOnFailure) {
  const fs::path dir = testing::CreateTestDir();
  const fs::path target = dir / "out.txt";
  EXPECT_THROW(WriteStreamAtomically(target,
                                     [](std::ostream& out) {
                                       out << "half";
                                       throw InvalidArgument("boom");
                                     }),
               InvalidArgument);
  EXPECT_FALSE(fs::exists(target));
  EXPECT_TRUE(fs::is_empty(dir));  // the temporary file is gone too
  WriteStreamAtomically(target, [](std::ostream& out) { out << "whole"; });
  EXPECT_EQ(ReadFileToString(target), "whole");
  EXPECT_TRUE(TemporaryPathFor(dir / "a.png").extension() == ".png");
}

TEST(FileUtils, MissingFileIsIoError) {
  EXPECT_THROW(ReadFileToString("/nonexistent/m3vs"), IoError);
  EXPECT_THROW(RequireDirectory("/nonexistent/m3vs"), IoError);
}

TEST(TensorChecks, ShapeContract) {
  auto k = at::zeros({2, 3, 3});
  EXPECT_NO_THROW(CheckShape(k, {kAnyDim, 3, 3}, "K"));
  try {
    CheckShape(k, {kAnyDim, 4, 4}, "E");
    FAIL() << "no throw";
  } catch (const InvalidArgument& e) {
    EXPECT_EQ(std::string(e.what()), "E: expected shape (*, 4, 4), got (2, 3, 3)");
  }
  EXPECT_THROW(CheckFloating(at::zeros({1}, at::kLong), "x"), InvalidArgument);
}

TEST(System, ParallelForCoversRangeAndRethrows) {
  std::vector<std::atomic<int>> hits(1000);
  ParallelFor(
      0, 1000, [&](int64_t i) { hits[i]++; }, 4);
  for (auto& h : hits) EXPECT_EQ(h.load(), 1);
  EXPECT_THROW(ParallelFor(
                   0,
                   10,
                   [](int64_t i) {
                     if (i == 7) throw DataError("bad");
                   },
                   3),
               DataError);
  EXPECT_GT(PeakRssBytes(), 0);
}

TEST(ConfigValues, ParseOrNameTheKey) {
  EXPECT_DOUBLE_EQ(ParseConfigDouble("a", " 1e-3 "), 1e-3);
  EXPECT_EQ(ParseConfigInt("a", "42"), 42);
  EXPECT_TRUE(ParseConfigBool("a", "true"));
  EXPECT_FALSE(ParseConfigBool("a", "off"));
  EXPECT_EQ(SplitConfigList("[1, 3,5 ,7]"), (std::vector<std::string>{"1", "3", "5", "7"}));
  EXPECT_TRUE(SplitConfigList(" ").empty());
  try {
    ParseConfigInt("train.epochs", "ten");
    FAIL();
  } catch (const InvalidArgument& e) {
    EXPECT_EQ(std::string(e.what()), "train.epochs: expected an integer, got 'ten'");
  }
  EXPECT_THROW(ParseConfigDouble("x", "1.5x"), InvalidArgument);
  EXPECT_THROW(ParseConfigInt("x", "1.5"), InvalidArgument);
  EXPECT_THROW(ParseConfigBool("x", "maybe"), InvalidArgument);
}

TEST(Progress, FormatDuration) {
  EXPECT_EQ(ProgressBar::FormatDuration(3.21), "3.2s");
  EXPECT_EQ(ProgressBar::FormatDuration(65), "1m05s");
  EXPECT_EQ(ProgressBar::FormatDuration(7260), "2h01m");
  ProgressBar bar("test", 3, "it", /*enabled=*/false);
  bar.Tick(2);
  EXPECT_EQ(bar.done(), 2);
}

}  // namespace
}  // namespace m3vs
