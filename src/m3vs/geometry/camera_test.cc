#include "m3vs/geometry/camera.h"

#include <ATen/ATen.h>

#include "m3vs/geometry/homography_warp.h"
#include "m3vs/geometry/projection.h"
#include "m3vs/util/errors.h"

#include "tests/testing.h"

namespace m3vs::geometry {
namespace {

at::Tensor TestK() {
  return at::tensor({100.0f, 0.0f, 31.5f, 0.0f, 110.0f, 23.5f, 0.0f, 0.0f, 1.0f}).view({1, 3, 3});
}

// cam_from_world with a rotation about the axis (1, 2, 3) and a translation.
at::Tensor TestPose() {
  auto axis = at::tensor({1.0, 2.0, 3.0});
  axis = axis / axis.norm() * 0.2;
  auto kx = at::zeros({3, 3}, at::kDouble);
  kx[0][1] = -axis[2];
  kx[0][2] = axis[1];
  kx[1][0] = axis[2];
  kx[1][2] = -axis[0];
  kx[2][0] = -axis[1];
  kx[2][1] = axis[0];
  auto r = at::matrix_exp(kx);
  auto e = at::eye(4, at::kDouble);
  e.narrow(0, 0, 3).narrow(1, 0, 3).copy_(r);
  e[0][3] = 0.3;
  e[1][3] = -0.2;
  e[2][3] = 0.5;
  return e.to(at::kFloat).unsqueeze(0);
}

TEST(CameraTest, ScaleIntrinsicsReturnsScaledCopy) {
  auto k = TestK();
  auto original = k.clone();
  auto k4 = ScaleIntrinsics(k, 0.25);
  EXPECT_TRUE(at::equal(k, original));  // never in place
  EXPECT_FLOAT_EQ(k4[0][0][0].item<float>(), 25.0f);
  EXPECT_FLOAT_EQ(k4[0][1][1].item<float>(), 27.5f);
  EXPECT_FLOAT_EQ(k4[0][0][2].item<float>(), 31.5f / 4);
  EXPECT_FLOAT_EQ(k4[0][1][2].item<float>(), 23.5f / 4);
  EXPECT_FLOAT_EQ(k4[0][2][2].item<float>(), 1.0f);
  auto k2 = ScaleIntrinsics(k, 2.0, 0.5);
  EXPECT_FLOAT_EQ(k2[0][0][0].item<float>(), 200.0f);
  EXPECT_FLOAT_EQ(k2[0][1][1].item<float>(), 55.0f);
  auto kc = CropIntrinsics(k, 3, 4);
  EXPECT_FLOAT_EQ(kc[0][0][2].item<float>(), 28.5f);
  EXPECT_FLOAT_EQ(kc[0][1][2].item<float>(), 19.5f);
  EXPECT_THROW(ScaleIntrinsics(k, -1.0), InvalidArgument);
  EXPECT_THROW(ScaleIntrinsics(at::zeros({3, 4}), 2.0), InvalidArgument);
}

// Cofactor inverses equal LU inverses, batched, in values and gradients; the 4x4 one also for
// matrices that are not rigid (a scaled, sheared rotation and a non-affine last row).
TEST(CameraTest, SmallInversesEqualAtenInverse) {
  auto m3 =
      at::eye(3, at::kDouble).expand({2, 4, 3, 3}) + 0.3 * at::randn({2, 4, 3, 3}, at::kDouble);
  EXPECT_ALLCLOSE(Inverse3x3(m3), at::inverse(m3), 1e-10, 1e-12);
  auto m4 = at::eye(4, at::kDouble).expand({5, 4, 4}) + 0.3 * at::randn({5, 4, 4}, at::kDouble);
  EXPECT_ALLCLOSE(Inverse4x4(m4), at::inverse(m4), 1e-10, 1e-12);
  EXPECT_ALLCLOSE(Inverse3x3(TestK()), at::inverse(TestK()), 1e-6, 1e-9);
  auto a = m4.clone().requires_grad_(), b = m4.clone().requires_grad_();
  auto upstream = at::randn({5, 4, 4}, at::kDouble);
  (Inverse4x4(a) * upstream).sum().backward();
  (at::inverse(b) * upstream).sum().backward();
  EXPECT_ALLCLOSE(a.grad(), b.grad(), 1e-9, 1e-11);
  EXPECT_THROW(Inverse3x3(at::eye(4)), InvalidArgument);
}

TEST(CameraTest, InvertRigidIsInverse) {
  auto e = TestPose();
  EXPECT_ALLCLOSE(at::matmul(InvertRigid(e), e), at::eye(4).unsqueeze(0), 1e-5, 1e-6);
  EXPECT_ALLCLOSE(InvertRigid(e), at::inverse(e), 1e-5, 1e-6);
}

TEST(CameraTest, RelativeTransformInvertsInFullWhenAsked) {
  auto target = TestPose().to(at::kDouble), source = TestPose().to(at::kDouble);
  source[0][0][3] += 0.1;
  // A rigid source (to float precision: TestPose is float): both inverses agree.
  EXPECT_ALLCLOSE(RelativeTransform(target, source, TransformInverse::kGeneral),
                  RelativeTransform(target, source),
                  1e-6,
                  1e-6);
  // A rotation block orthonormal only to 3 digits (a printed cam.txt): only kGeneral gives the
  // identity for a view relative to itself.
  auto rounded = (source * 1000).round() / 1000;
  EXPECT_ALLCLOSE(RelativeTransform(rounded, rounded, TransformInverse::kGeneral),
                  at::eye(4, at::kDouble).unsqueeze(0),
                  1e-12,
                  1e-12);
  EXPECT_GT(
      (RelativeTransform(rounded, rounded) - at::eye(4, at::kDouble)).abs().max().item<double>(),
      1e-5);
}

TEST(ProjectionTest, BackProjectThenProjectIsIdentity) {
  auto k = TestK();
  auto e = TestPose();
  const int64_t h = 6, w = 8;
  auto depth = at::rand({1, h, w}) * 2 + 1;
  auto cam = DepthToCameraPoints(depth, k);  // (1, 3, H, W)
  ASSERT_EQ(cam.sizes(), (at::IntArrayRef{1, 3, h, w}));
  EXPECT_ALLCLOSE(cam.select(1, 2), depth, 1e-6, 1e-6);
  auto projection = ProjectPoints(cam.view({1, 3, h * w}), k);
  auto grid = PixelGrid({0, 0, w, h}, at::TensorOptions(at::kFloat));
  EXPECT_ALLCLOSE(projection.pixels[0], grid.narrow(0, 0, 2), 1e-5, 1e-4);
  // World points map back to the camera points.
  auto world = DepthToWorldPoints(depth, k, e);
  auto back = TransformPoints(e, world.view({1, 3, h * w})).view({1, 3, h, w});
  EXPECT_ALLCLOSE(back, cam, 1e-5, 1e-5);
  // A window shifts the pixel coordinates.
  auto shifted = DepthToCameraPoints(depth, k, {2, 1, 0, 0});
  auto expected =
      DepthToCameraPoints(at::ones({1, 1 + h, 2 + w}), k).narrow(2, 1, h).narrow(3, 2, w) *
      depth.unsqueeze(1);
  EXPECT_ALLCLOSE(shifted, expected, 1e-5, 1e-6);
}

TEST(ProjectionTest, RejectsBadShapes) {
  EXPECT_THROW(DepthToCameraPoints(at::ones({2, 3}), TestK()), InvalidArgument);
  EXPECT_THROW(DepthToCameraPoints(at::ones({2, 3, 4}), TestK()), InvalidArgument);
  EXPECT_THROW(PixelWindow({3, 0, 8, 4}).Resolve(4, 8), InvalidArgument);
}

TEST(WarpByDepthTest, SameCameraGivesOwnPixels) {
  auto k = TestK();
  auto e = TestPose();
  auto depth = at::rand({1, 5, 7}) + 1;
  auto warp = WarpByDepth(depth, k, k, RelativeTransform(e, e), 5, 7);
  auto grid = PixelGrid({0, 0, 7, 5}, at::TensorOptions(at::kFloat));
  EXPECT_ALLCLOSE(warp.pixels.view({35, 2}).t(), grid.narrow(0, 0, 2), 1e-4, 1e-4);
  EXPECT_TRUE(warp.valid.all().item<bool>());
  // Sampling an image at its own pixels reproduces it.
  auto image = at::rand({1, 3, 5, 7});
  EXPECT_ALLCLOSE(SampleBilinear(image, warp.grid), image, 1e-4, 1e-4);
  // A camera behind the points sees nothing valid.
  auto behind = e.clone();
  behind[0][2][3] = -10.0f;
  EXPECT_FALSE(
      WarpByDepth(depth, k, k, RelativeTransform(behind, e), 5, 7).valid.any().item<bool>());
}

TEST(WarpByDepthTest, MasksDepthsAtMostMinDepthAndClampsValidPixelsOntoTheSource) {
  auto k = TestK();
  auto e = TestPose();
  auto depth = at::rand({1, 5, 7}) + 1;
  depth[0][1][2] = 0.5f;
  depth[0][3][4] = -1.0f;
  auto warp = WarpByDepth(depth, k, k, RelativeTransform(e, e), 5, 7, /*min_depth=*/0.75);
  EXPECT_EQ(warp.valid.logical_not().sum().item<int64_t>(), 2);
  EXPECT_FALSE(warp.valid[0][1][2].item<bool>());
  EXPECT_FALSE(warp.valid[0][3][4].item<bool>());
  // Valid pixels lie on the source, exactly: bilinear sampling reads only real pixels.
  auto x = warp.pixels.select(-1, 0).masked_select(warp.valid);
  auto y = warp.pixels.select(-1, 1).masked_select(warp.valid);
  EXPECT_GE(x.min().item<float>(), 0.0f);
  EXPECT_LE(x.max().item<float>(), 6.0f);
  EXPECT_GE(y.min().item<float>(), 0.0f);
  EXPECT_LE(y.max().item<float>(), 4.0f);
  EXPECT_EQ(warp.pixels[0][4][6][0].item<float>(), 6.0f);  // the corner, clamped from round-off
}

TEST(WarpByDepthTest, GradientReachesDepth) {
  auto k = TestK();
  auto e = TestPose();
  auto src_e = e.clone();
  src_e[0][0][3] += 0.1f;
  auto depth = (at::rand({1, 6, 8}) + 2).set_requires_grad(true);
  auto image = at::rand({1, 3, 6, 8});
  auto warp = WarpByDepth(depth, k, k, RelativeTransform(src_e, e), 6, 8);
  SampleBilinear(image, warp.grid).sum().backward();
  ASSERT_TRUE(depth.grad().defined());
  EXPECT_GT(depth.grad().abs().sum().item<double>(), 0.0);
}

}  // namespace
}  // namespace m3vs::geometry
