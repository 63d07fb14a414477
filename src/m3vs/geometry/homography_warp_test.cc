#include "m3vs/geometry/homography_warp.h"

#include <ATen/ATen.h>

#include <cmath>

#include "m3vs/geometry/camera.h"
#include "m3vs/util/errors.h"

#include "tests/testing.h"

namespace m3vs::geometry {
namespace {

// A smooth texture on the plane z = kPlaneDepth of the world (= reference camera) frame.
constexpr double kPlaneDepth = 5.0;
at::Tensor Texture(const at::Tensor& x, const at::Tensor& y) {
  return at::stack(
      {at::sin(x * 3.0) * at::cos(y * 2.0), at::cos(x * 2.0 + y), at::sin(x + y * 3.0)},
      0);  // (3, ...)
}

// Renders the textured plane in a camera (K (3,3), cam_from_world (4,4), double) -> (1, 3, h, w).
at::Tensor RenderPlane(const at::Tensor& k,
                       const at::Tensor& cam_from_world,
                       int64_t h,
                       int64_t w) {
  auto world_from_cam = InvertRigid(cam_from_world);
  auto rays = at::matmul(world_from_cam.narrow(0, 0, 3).narrow(1, 0, 3),
                         at::matmul(at::inverse(k), PixelGrid({0, 0, w, h}, at::kDouble)));
  auto center = world_from_cam.narrow(0, 0, 3).select(1, 3);  // (3)
  auto s = (kPlaneDepth - center[2]) / rays[2];
  auto x = center[0] + s * rays[0], y = center[1] + s * rays[1];
  return Texture(x, y).view({1, 3, h, w}).to(at::kFloat);
}

struct Scene {
  at::Tensor k, ref_e, src_e, ref_image, src_image;
  int64_t h = 48, w = 64;
};

Scene MakeScene(const at::Tensor& src_e) {
  Scene s;
  s.k = at::tensor({80.0, 0.0, 31.5, 0.0, 80.0, 23.5, 0.0, 0.0, 1.0}, at::kDouble).view({3, 3});
  s.ref_e = at::eye(4, at::kDouble);
  s.src_e = src_e;
  s.ref_image = RenderPlane(s.k, s.ref_e, s.h, s.w);
  s.src_image = RenderPlane(s.k, s.src_e, s.h, s.w);
  return s;
}

at::Tensor B(const at::Tensor& t) { return t.to(at::kFloat).unsqueeze(0); }

TEST(HomographyWarpTest, IntegerShiftReproducesReferenceExactly) {
  // Translation by 0.25 at depth 5 with f = 80 is a shift of exactly 4 pixels.
  auto e = at::eye(4, at::kDouble);
  e[0][3] = -0.25;
  auto s = MakeScene(e);
  auto depths = at::tensor({4.0f, 4.5f, 5.0f, 5.5f, 6.0f}).view({1, 5});
  auto warped = HomographyWarp(s.src_image, B(s.k), B(s.src_e), B(s.k), B(s.ref_e), depths);
  ASSERT_EQ(warped.sizes(), (at::IntArrayRef{1, 3, 5, s.h, s.w}));
  // Source pixel x - 4 is visible for x >= 4.
  auto at_true = warped.select(2, 2).narrow(3, 4, s.w - 4);
  EXPECT_ALLCLOSE(at_true, s.ref_image.narrow(3, 4, s.w - 4), 1e-4, 1e-4);
  // Columns that project outside the source are zero-padded.
  EXPECT_EQ(warped.select(2, 2).narrow(3, 0, 3).abs().max().item<float>(), 0.0f);
}

TEST(HomographyWarpTest, GeneralPoseTrueDepthReproducesReferenceAndMinimisesCost) {
  // A small rotation about y and a translation with a z component.
  const double a = 0.03;
  auto e = at::eye(4, at::kDouble);
  e[0][0] = std::cos(a);
  e[0][2] = std::sin(a);
  e[2][0] = -std::sin(a);
  e[2][2] = std::cos(a);
  e[0][3] = -0.3;
  e[1][3] = 0.1;
  e[2][3] = 0.2;
  auto s = MakeScene(e);
  const int64_t d = 21;
  auto depths = at::linspace(4.0, 6.0, d).view({1, d}).to(at::kFloat);  // index 10 is 5.0
  auto warped = HomographyWarp(s.src_image, B(s.k), B(s.src_e), B(s.k), B(s.ref_e), depths);
  // Where the source sees the plane, the true-depth slice equals the reference image up to
  // bilinear interpolation error of the smooth texture.
  // Reference pixels whose true-depth projection has full bilinear support 3 pixels inside the
  // source (the other hypotheses move them by at most ~1.5 px).
  auto true_warp = WarpByDepth(at::full({1, s.h, s.w}, kPlaneDepth),
                               B(s.k),
                               B(s.k),
                               RelativeTransform(B(s.src_e), B(s.ref_e)),
                               s.h,
                               s.w);
  auto px = true_warp.pixels.select(-1, 0), py = true_warp.pixels.select(-1, 1);
  auto valid = (px >= 3) & (px <= s.w - 4) & (py >= 3) & (py <= s.h - 4);  // (1, H, W)
  auto diff = (warped.select(2, 10) - s.ref_image).abs().amax(1);
  ASSERT_GT(valid.sum().item<int64_t>(), s.h * s.w / 2);
  EXPECT_LT(diff.masked_select(valid).max().item<float>(), 0.03f);
  // The photo-consistency cost over the common valid area is lowest at the true hypothesis.
  auto cost = ((warped - s.ref_image.unsqueeze(2)).pow(2).sum(1) * valid.unsqueeze(1))
                  .sum({2, 3});  // (1, D)
  EXPECT_EQ(cost.argmin(1).item<int64_t>(), 10);
}

TEST(HomographyWarpTest, WindowMatchesCropOfFullWarp) {
  auto e = at::eye(4, at::kDouble);
  e[0][3] = -0.3;
  e[1][3] = 0.05;
  auto s = MakeScene(e);
  auto depths = at::tensor({4.5f, 5.0f, 5.5f}).view({1, 3});
  auto full = HomographyWarp(s.src_image, B(s.k), B(s.src_e), B(s.k), B(s.ref_e), depths);
  auto part =
      HomographyWarp(s.src_image, B(s.k), B(s.src_e), B(s.k), B(s.ref_e), depths, {8, 16, 24, 16});
  ASSERT_EQ(part.sizes(), (at::IntArrayRef{1, 3, 3, 16, 24}));
  EXPECT_ALLCLOSE(part, full.narrow(3, 16, 16).narrow(4, 8, 24), 1e-6, 1e-6);
}

TEST(HomographyWarpTest, GradientFlowsToFeaturesOnly) {
  auto e = at::eye(4, at::kDouble);
  e[0][3] = -0.3;
  auto s = MakeScene(e);
  auto feature = s.src_image.clone().set_requires_grad(true);
  auto depths = at::tensor({5.0f}).view({1, 1});
  HomographyWarp(feature, B(s.k), B(s.src_e), B(s.k), B(s.ref_e), depths).sum().backward();
  ASSERT_TRUE(feature.grad().defined());
  EXPECT_GT(feature.grad().abs().sum().item<double>(), 0.0);
}

TEST(SampleBilinearTest, BorderPaddingRepeatsTheEdgeAndZerosPaddingIsZero) {
  auto src = at::arange(12, at::kFloat).view({1, 1, 3, 4}) + 1;  // 1 .. 12, row-major
  // Pixel (-1, 1) (left of row 1) and (5, 2) (right of the last row).
  auto grid = NormalizePixels(at::tensor({-1.0f, 1.0f, 5.0f, 2.0f}).view({1, 1, 2, 2}), 3, 4);
  auto border = SampleBilinear(src, grid, Padding::kBorder);
  EXPECT_FLOAT_EQ(border[0][0][0][0].item<float>(), 5.0f);
  EXPECT_FLOAT_EQ(border[0][0][0][1].item<float>(), 12.0f);
  EXPECT_EQ(SampleBilinear(src, grid).abs().max().item<float>(), 0.0f);
}

TEST(HomographyWarpTest, RejectsBadShapes) {
  auto k = at::eye(3).unsqueeze(0), e = at::eye(4).unsqueeze(0);
  auto f = at::rand({1, 2, 8, 8});
  EXPECT_THROW(HomographyWarp(f, k, e, k, e, at::ones({1})), InvalidArgument);
  EXPECT_THROW(HomographyWarp(f, k, e, k, e, at::ones({2, 3})), InvalidArgument);
  EXPECT_THROW(HomographyWarp(f, at::eye(3), e, k, e, at::ones({1, 3})), InvalidArgument);
  EXPECT_THROW(HomographyWarp(at::rand({2, 8, 8}), k, e, k, e, at::ones({1, 3})), InvalidArgument);
}

}  // namespace
}  // namespace m3vs::geometry
