#include "m3vs/data/sample.h"

#include <ATen/Functions.h>
#include <gtest/gtest.h>

#include "m3vs/util/errors.h"

#include "tests/testing.h"

namespace m3vs::data {
namespace {

MvsSample MakeSample(int v, int h, int w, int d, bool gt, float fill) {
  MvsSample s;
  s.images = at::full({v, 3, h, w}, fill, at::kFloat);
  s.intrinsics = at::eye(3, at::kFloat).repeat({v, 1, 1});
  s.extrinsics = at::eye(4, at::kFloat).repeat({v, 1, 1});
  s.depth_values = MakeDepthValues(425.0, 2.65, d);
  if (gt) {
    s.depth_gt = at::full({h / 4, w / 4}, 500.0f, at::kFloat);
    s.mask = at::ones({h / 4, w / 4}, at::kFloat);
  }
  s.scan = "scan" + std::to_string(static_cast<int>(fill));
  s.ref_view = static_cast<int>(fill);
  for (int i = 1; i < v; ++i) s.src_views.push_back(i);
  s.light = 3;
  return s;
}

TEST(Sample, DepthValuesAreExactlyDValues) {
  const at::Tensor dv = MakeDepthValues(425.0, 2.5 * 1.06, 192);
  ASSERT_EQ(dv.sizes(), (at::IntArrayRef{192}));
  EXPECT_EQ(dv.scalar_type(), at::kFloat);
  EXPECT_FLOAT_EQ(dv[0].item<float>(), 425.0f);
  EXPECT_FLOAT_EQ(dv[191].item<float>(), 931.15f);
  EXPECT_FLOAT_EQ(dv[100].item<float>(), static_cast<float>(425.0 + 100 * 2.65));
}

TEST(Sample, CollateStacksWithALeadingBatchDimension) {
  const MvsBatch batch =
      Collate({MakeSample(3, 64, 96, 8, true, 1), MakeSample(3, 64, 96, 8, true, 2)});
  const geometry::ViewBatch& views = batch.views;
  EXPECT_NO_THROW(views.Check());
  EXPECT_EQ(views.size(), 2);
  EXPECT_EQ(views.images.sizes(), (at::IntArrayRef{2, 3, 3, 64, 96}));
  EXPECT_EQ(views.intrinsics.sizes(), (at::IntArrayRef{2, 3, 3, 3}));
  EXPECT_EQ(views.extrinsics.sizes(), (at::IntArrayRef{2, 3, 4, 4}));
  EXPECT_EQ(views.depth_values.sizes(), (at::IntArrayRef{2, 8}));
  EXPECT_EQ(views.depth_gt.sizes(), (at::IntArrayRef{2, 16, 24}));
  EXPECT_EQ(views.mask.sizes(), (at::IntArrayRef{2, 16, 24}));
  EXPECT_EQ(views.images[1][2][0][5][7].item<float>(), 2.0f);
  EXPECT_EQ(views.images[0][0][0][0][0].item<float>(), 1.0f);
  EXPECT_EQ(batch.scans, (std::vector<std::string>{"scan1", "scan2"}));
  EXPECT_EQ(batch.ref_views, (std::vector<int>{1, 2}));
  EXPECT_EQ(batch.src_views[1], (std::vector<int>{1, 2}));
  EXPECT_EQ(batch.lights, (std::vector<int>{3, 3}));
}

TEST(Sample, CollateRejectsMismatches) {
  EXPECT_THROW(Collate({}), InvalidArgument);
  EXPECT_THROW(Collate({MakeSample(3, 64, 96, 8, true, 1), MakeSample(3, 64, 64, 8, true, 1)}),
               InvalidArgument);
  EXPECT_THROW(Collate({MakeSample(3, 64, 96, 8, true, 1), MakeSample(3, 64, 96, 8, false, 1)}),
               InvalidArgument);
  const MvsBatch no_gt = Collate({MakeSample(2, 32, 32, 4, false, 1)});
  EXPECT_FALSE(no_gt.views.has_depth_gt());
  EXPECT_FALSE(no_gt.views.mask.defined());
}

// AsBatch is a batch of one that shares the sample's memory (no copy before the device move).
TEST(Sample, AsBatchIsABatchOfOneSharingTheSample) {
  const MvsSample s = MakeSample(3, 64, 96, 8, true, 1);
  const geometry::ViewBatch b = AsBatch(s);
  EXPECT_NO_THROW(b.Check());
  EXPECT_EQ(b.images.sizes(), (at::IntArrayRef{1, 3, 3, 64, 96}));
  EXPECT_EQ(b.depth_values.sizes(), (at::IntArrayRef{1, 8}));
  EXPECT_EQ(b.mask.sizes(), (at::IntArrayRef{1, 16, 24}));
  EXPECT_EQ(b.images.data_ptr(), s.images.data_ptr());
  EXPECT_EQ(b.depth_gt.data_ptr(), s.depth_gt.data_ptr());
  EXPECT_FALSE(AsBatch(MakeSample(2, 32, 32, 8, false, 1)).depth_gt.defined());
}

TEST(Sample, CheckSampleValidatesShapes) {
  MvsSample s = MakeSample(3, 64, 96, 8, true, 1);
  EXPECT_NO_THROW(CheckSample(s));
  s.depth_gt = at::zeros({64, 96}, at::kFloat);  // full resolution instead of 1/4
  EXPECT_THROW(CheckSample(s), InvalidArgument);
  s = MakeSample(3, 64, 96, 8, false, 1);
  s.src_views.pop_back();
  EXPECT_THROW(CheckSample(s), InvalidArgument);
  s = MakeSample(3, 64, 96, 8, false, 1);
  s.intrinsics = s.intrinsics.to(at::kDouble);
  EXPECT_THROW(CheckSample(s), InvalidArgument);
}

}  // namespace
}  // namespace m3vs::data
