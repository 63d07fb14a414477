#include "m3vs/geometry/views.h"

#include <ATen/ATen.h>
#include <gtest/gtest.h>

#include <string>

#include "m3vs/util/errors.h"

#include "tests/testing.h"

namespace m3vs::geometry {
namespace {

ViewBatch MakeBatch(int64_t b, int64_t v, int64_t h, int64_t w, int64_t d, bool gt) {
  ViewBatch batch;
  batch.images = at::rand({b, v, 3, h, w});
  batch.intrinsics = at::eye(3).repeat({b, v, 1, 1});
  batch.extrinsics = at::eye(4).repeat({b, v, 1, 1});
  batch.depth_values = at::arange(d, at::kFloat).repeat({b, 1}) + 425;
  if (gt) {
    batch.depth_gt = at::full({b, h / 4, w / 4}, 500.0f);
    batch.mask = at::ones({b, h / 4, w / 4});
  }
  return batch;
}

// The InvalidArgument message of batch.Check(), or "" when it passes.
std::string CheckMessage(const ViewBatch& batch) {
  try {
    batch.Check();
  } catch (const InvalidArgument& e) {
    return e.what();
  }
  return "";
}

TEST(ViewBatch, SizesAndCheckOfAValidBatch) {
  const ViewBatch batch = MakeBatch(2, 3, 64, 96, 8, true);
  EXPECT_EQ(CheckMessage(batch), "");
  EXPECT_EQ(batch.size(), 2);
  EXPECT_EQ(batch.num_views(), 3);
  EXPECT_EQ(batch.num_depth(), 8);
  EXPECT_EQ(batch.height(), 64);
  EXPECT_EQ(batch.width(), 96);
  EXPECT_TRUE(batch.has_depth_gt());
  EXPECT_EQ(batch.ToString(), "B=2 V=3 H=64 W=96 D=8 depth_gt=1 device=cpu");
  EXPECT_EQ(CheckMessage(MakeBatch(1, 2, 32, 32, 8, false)), "");
  EXPECT_EQ(ViewBatch().size(), 0);
  EXPECT_EQ(ViewBatch().ToString(), "B=0");
}

// Each bad tensor is named in the message, with the shape or dtype that is wrong.
TEST(ViewBatch, CheckNamesTheBadTensor) {
  ViewBatch b = MakeBatch(2, 3, 64, 96, 8, true);
  b.intrinsics = b.intrinsics.narrow(1, 0, 2);
  EXPECT_NE(CheckMessage(b).find("ViewBatch.intrinsics: expected shape (2, 3, 3, 3), got (2, 2, 3, "
                                 "3)"),
            std::string::npos)
      << CheckMessage(b);
  b = MakeBatch(2, 3, 64, 96, 8, true);
  b.extrinsics = b.extrinsics.to(at::kDouble);
  EXPECT_NE(CheckMessage(b).find("ViewBatch.extrinsics: expected float32, got Double"),
            std::string::npos)
      << CheckMessage(b);
  b = MakeBatch(2, 3, 64, 96, 8, true);
  b.depth_values = b.depth_values[0];
  EXPECT_NE(CheckMessage(b).find("ViewBatch.depth_values: expected shape (2, *)"),
            std::string::npos);
  b = MakeBatch(2, 3, 64, 96, 8, true);
  b.images = b.images.select(2, 0);
  EXPECT_NE(CheckMessage(b).find("ViewBatch.images: expected shape"), std::string::npos);
  b = MakeBatch(2, 3, 64, 96, 8, true);
  b.depth_gt = at::zeros({2, 64, 96});
  EXPECT_NE(CheckMessage(b).find("ViewBatch.depth_gt: expected shape (2, 16, 24)"),
            std::string::npos);
  b = MakeBatch(2, 3, 64, 96, 8, true);
  b.mask = at::Tensor();
  EXPECT_NE(CheckMessage(b).find("depth_gt and mask"), std::string::npos);
  b = MakeBatch(2, 3, 64, 96, 8, true);
  b.mask = b.mask.to(at::kBool);
  EXPECT_NE(CheckMessage(b).find("ViewBatch.mask: expected float32"), std::string::npos);
}

// To() moves every defined tensor (the meta device needs no accelerator), leaves undefined ones
// undefined and does not touch the source.
TEST(ViewBatch, ToMovesEveryTensor) {
  const ViewBatch gt = MakeBatch(1, 2, 32, 32, 8, true);
  const ViewBatch moved = gt.To(c10::Device(c10::kMeta));
  for (const at::Tensor* t : {&moved.images,
                              &moved.intrinsics,
                              &moved.extrinsics,
                              &moved.depth_values,
                              &moved.depth_gt,
                              &moved.mask}) {
    EXPECT_TRUE(t->is_meta());
  }
  EXPECT_TRUE(gt.images.device().is_cpu());
  EXPECT_EQ(moved.images.sizes(), gt.images.sizes());
  const ViewBatch no_gt = MakeBatch(1, 2, 32, 32, 8, false).To(c10::Device(c10::kMeta));
  EXPECT_TRUE(no_gt.images.is_meta());
  EXPECT_FALSE(no_gt.depth_gt.defined());
  EXPECT_FALSE(no_gt.mask.defined());
  // On the same device the tensors are shared, not copied.
  const ViewBatch same = gt.To(c10::Device(c10::kCPU), /*non_blocking=*/false);
  EXPECT_TRUE(same.images.is_same(gt.images));
  EXPECT_TRUE(same.depth_gt.is_same(gt.depth_gt));
}

// Device mismatches within a batch are caught (a half-moved batch).
TEST(ViewBatch, CheckRejectsMixedDevices) {
  ViewBatch b = MakeBatch(1, 2, 32, 32, 8, true);
  b.depth_values = b.depth_values.to(c10::Device(c10::kMeta));
  EXPECT_NE(CheckMessage(b).find("ViewBatch.depth_values: on meta"), std::string::npos)
      << CheckMessage(b);
}

}  // namespace
}  // namespace m3vs::geometry
