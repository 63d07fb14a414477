#include <ATen/ATen.h>
#include <gtest/gtest.h>
#include <torch/autograd.h>

#include <cmath>

#include "m3vs/geometry/camera.h"
#include "m3vs/geometry/homography_warp.h"
#include "m3vs/loss/multi_metric_loss.h"
#include "m3vs/loss/pixel_loss.h"
#include "m3vs/loss/reproject.h"
#include "m3vs/util/errors.h"

#include "tests/testing.h"

namespace m3vs::loss {
namespace {

constexpr double kPi = 3.14159265358979323846;

// A fronto-parallel textured plane Z = kPlaneZ (world = reference camera frame) seen by pinhole
// cameras. Images are rendered analytically, so every resolution (image, 1/4 grid, VGG layer grid)
// is exact under the integer-pixel-centre convention.
constexpr double kPlaneZ = 1.0;
constexpr int64_t kH = 96;  // image size; the 1/4 grid is 24 x 32
constexpr int64_t kW = 128;

at::Tensor Intrinsics(double scale = 1.0) {
  return at::tensor({90.0, 0.0, 64.0, 0.0, 90.0, 48.0, 0.0, 0.0, 1.0}, at::kDouble).view({3, 3}) *
         at::tensor({scale, scale, scale, scale, scale, scale, 0.0, 0.0, 1.0}, at::kDouble)
             .view({3, 3});
}

// world -> camera for a camera at `centre` rotated by `yaw` about the y axis.
at::Tensor Extrinsics(double yaw, double cx, double cy, double cz) {
  const double c = std::cos(yaw);
  const double s = std::sin(yaw);
  auto r = at::tensor({c, 0.0, s, 0.0, 1.0, 0.0, -s, 0.0, c}, at::kDouble).view({3, 3});
  auto centre = at::tensor({cx, cy, cz}, at::kDouble).view({3, 1});
  auto e = at::eye(4, at::kDouble);
  e.narrow(0, 0, 3).narrow(1, 0, 3).copy_(r);
  e.narrow(0, 0, 3).narrow(1, 3, 1).copy_(-at::matmul(r, centre));
  return e;
}

// (3, h, w) colours of the plane seen by (K, E) at pixel centres (u, v). `period` scales the
// texture's wavelengths (0.23 .. 0.4 world units at 1).
at::Tensor Render(
    const at::Tensor& k, const at::Tensor& e, int64_t h, int64_t w, double period = 1.0) {
  const auto r = e.narrow(0, 0, 3).narrow(1, 0, 3);
  const auto t = e.narrow(0, 0, 3).narrow(1, 3, 1);
  const auto centre = -at::matmul(r.t(), t);  // (3, 1)
  const auto xs = at::arange(w, at::kDouble).view({1, w}).expand({h, w});
  const auto ys = at::arange(h, at::kDouble).view({h, 1}).expand({h, w});
  const auto pix = at::stack({xs, ys, at::ones({h, w}, at::kDouble)}, 0).view({3, h * w});
  const auto dir = at::matmul(r.t(), at::matmul(at::inverse(k), pix));  // world rays
  const auto s = (kPlaneZ - centre[2]) / dir[2];
  const auto X = (centre[0] + s * dir[0]) / period;
  const auto Y = (centre[1] + s * dir[1]) / period;
  const auto c0 = 0.5 + 0.2 * at::sin(2 * kPi * X / 0.31) + 0.15 * at::cos(2 * kPi * Y / 0.23);
  const auto c1 = 0.5 + 0.25 * at::sin(2 * kPi * (X + Y) / 0.27);
  const auto c2 = 0.5 + 0.2 * at::cos(2 * kPi * (X - 0.5 * Y) / 0.35) * at::sin(2 * kPi * Y / 0.4);
  return at::stack({c0, c1, c2}, 0).view({3, h, w}).to(at::kFloat);
}

struct Scene {
  at::Tensor images;      // (1, V, 3, kH, kW)
  at::Tensor intrinsics;  // (1, V, 3, 3)
  at::Tensor extrinsics;  // (1, V, 4, 4)
  at::Tensor depth;       // (1, kH / 4, kW / 4), the true depth
  std::vector<at::Tensor> cams;
};

// Reference at the origin plus the given source cameras (all with the same K).
Scene MakeScene(const std::vector<at::Tensor>& source_extrinsics) {
  std::vector<at::Tensor> es = {at::eye(4, at::kDouble)};
  es.insert(es.end(), source_extrinsics.begin(), source_extrinsics.end());
  std::vector<at::Tensor> imgs, ks;
  for (const auto& e : es) {
    imgs.push_back(Render(Intrinsics(), e, kH, kW));
    ks.push_back(Intrinsics());
  }
  Scene s;
  s.images = at::stack(imgs, 0).unsqueeze(0);
  s.intrinsics = at::stack(ks, 0).unsqueeze(0).to(at::kFloat);
  s.extrinsics = at::stack(es, 0).unsqueeze(0).to(at::kFloat);
  s.depth = at::full({1, kH / 4, kW / 4}, kPlaneZ, at::kFloat);
  s.cams = es;
  return s;
}

// "Features" of stride s rendered exactly at the layer's grid (K / s), 4 channels, from a texture
// 3x coarser than the images' (the 1/8 and 1/16 grids would alias the fine one).
VggFeatures RenderedFeatures(const Scene& s, const std::vector<int>& layers) {
  VggFeatures f;
  f.layers = layers;
  for (int l : layers) {
    const int stride = VggLayerStride(l);
    std::vector<at::Tensor> views;
    for (const auto& e : s.cams) {
      const auto img = Render(Intrinsics(1.0 / stride), e, kH / stride, kW / stride, 3.0);
      views.push_back(at::cat({img, img.mean(0, true)}, 0));
    }
    f.maps.push_back(at::stack(views, 0).unsqueeze(0));
  }
  return f;
}

LossInputs Inputs(const Scene& s, const at::Tensor& depth, const VggFeatures* f = nullptr) {
  LossInputs in;
  in.images = s.images;
  in.intrinsics = s.intrinsics;
  in.extrinsics = s.extrinsics;
  in.depth = depth;
  in.features = f;
  return in;
}

LossOptions PixelOnly() {
  LossOptions o;
  o.feature.enabled = false;
  return o;
}

const Scene& StereoScene() {
  static const Scene scene = MakeScene({Extrinsics(-0.05, 0.25, 0.02, 0.0)});
  return scene;
}

TEST(MultiMetricLoss, EveryTermIsZeroUnderTheIdentityWarp) {
  // Two copies of the same camera and image: the warp is the identity.
  const Scene s = MakeScene({at::eye(4, at::kDouble)});
  const auto features = RenderedFeatures(s, {8, 15, 22, 29});
  LossOptions o;
  o.feature.layers = {{8, 0.2}, {15, 0.8}, {22, 0.4}, {29, 0.1}};
  const auto r = MultiMetricLoss(o).Compute(Inputs(s, s.depth, &features));
  EXPECT_NEAR(r.photo_colour.item<double>(), 0.0, 1e-6);
  EXPECT_NEAR(r.photo_gradient.item<double>(), 0.0, 1e-6);
  EXPECT_NEAR(r.ssim.item<double>(), 0.0, 1e-6);
  EXPECT_NEAR(r.smooth.item<double>(), 0.0, 1e-9);  // constant depth
  for (const auto& f : r.feature_per_layer) EXPECT_NEAR(f.item<double>(), 0.0, 1e-6);
  EXPECT_NEAR(r.total.item<double>(), 0.0, 1e-5);
  EXPECT_NEAR(r.valid_fraction.item<double>(), 1.0, 1e-9);
}

TEST(MultiMetricLoss, EveryTermIsPositiveWhenTheSourceDiffers) {
  Scene s = MakeScene({at::eye(4, at::kDouble)});
  auto features = RenderedFeatures(s, {8, 15, 22});
  // Different source content (same camera): noise on the source image and features.
  s.images.select(1, 1).add_(0.05 * at::randn_like(s.images.select(1, 1)));
  for (auto& m : features.maps) m.select(1, 1).add_(0.05 * at::randn_like(m.select(1, 1)));
  auto depth = s.depth + 0.01 * at::arange(kW / 4, at::kFloat).view({1, 1, kW / 4});
  const auto r = MultiMetricLoss(LossOptions()).Compute(Inputs(s, depth, &features));
  EXPECT_GT(r.photo_colour.item<double>(), 1e-3);
  EXPECT_GT(r.photo_gradient.item<double>(), 1e-3);
  EXPECT_GT(r.ssim.item<double>(), 1e-3);
  EXPECT_GT(r.smooth_first.item<double>(), 1e-3);
  for (const auto& f : r.feature_per_layer) EXPECT_GT(f.item<double>(), 1e-3);
}

TEST(MultiMetricLoss, TotalIsTheDocumentedWeightedSum) {
  const Scene& s = StereoScene();
  const auto features = RenderedFeatures(s, {8, 15, 22});
  LossOptions o;
  o.gamma_pixel = 1.3;
  o.gamma_feature = 0.7;
  o.photo.gradient_weight = 0.5;
  const auto depth = s.depth * 1.03;
  const auto r = MultiMetricLoss(o).Compute(Inputs(s, depth, &features));
  const double photo = r.photo_colour.item<double>() + 0.5 * r.photo_gradient.item<double>();
  EXPECT_NEAR(r.photo.item<double>(), photo, 1e-6);
  const double pixel = 0.8 * photo + 0.2 * r.ssim.item<double>() + 0.067 * r.smooth.item<double>();
  EXPECT_NEAR(r.pixel.item<double>(), pixel, 1e-6);
  const double feature = 0.2 * r.feature_per_layer[0].item<double>() +
                         0.8 * r.feature_per_layer[1].item<double>() +
                         0.4 * r.feature_per_layer[2].item<double>();
  EXPECT_NEAR(r.feature.item<double>(), feature, 1e-6);
  EXPECT_NEAR(r.total.item<double>(), 1.3 * pixel + 0.7 * feature, 1e-5);
  EXPECT_EQ(r.feature_layers, (std::vector<int>{8, 15, 22}));
  EXPECT_EQ(r.Scalars().size(), 15u);

  // Disabled terms are zero and do not enter the total.
  o.ssim.enabled = false;
  o.feature.enabled = false;
  const auto r2 = MultiMetricLoss(o).Compute(Inputs(s, depth));
  EXPECT_EQ(r2.ssim.item<double>(), 0.0);
  EXPECT_EQ(r2.feature.item<double>(), 0.0);
  EXPECT_NEAR(r2.total.item<double>(), 1.3 * (0.8 * photo + 0.067 * r.smooth.item<double>()), 1e-5);
}

TEST(MultiMetricLoss, PhotometricAndSsimAreMinimisedAtTheTrueDepth) {
  const Scene& s = StereoScene();
  const MultiMetricLoss loss(PixelOnly());
  const auto at_true = loss.Compute(Inputs(s, s.depth));
  EXPECT_GT(at_true.valid_fraction.item<double>(), 0.5);
  for (double f : {0.95, 1.05}) {
    const auto off = loss.Compute(Inputs(s, s.depth * f));
    EXPECT_LT(at_true.photo_colour.item<double>(), off.photo_colour.item<double>()) << f;
    EXPECT_LT(at_true.photo_gradient.item<double>(), off.photo_gradient.item<double>()) << f;
    EXPECT_LT(at_true.ssim.item<double>(), off.ssim.item<double>()) << f;
    EXPECT_LT(at_true.total.item<double>(), off.total.item<double>()) << f;
  }
  // At the true depth the remaining error is only the bilinear interpolation of the 1/4 grid.
  EXPECT_LT(at_true.photo_colour.item<double>(), 0.02);
}

TEST(MultiMetricLoss, FeatureLayersUseTheIntrinsicsOfTheirOwnScale) {
  const Scene& s = StereoScene();
  const auto features = RenderedFeatures(s, {8, 15, 22});
  LossOptions o;
  o.photo.enabled = o.ssim.enabled = o.smooth.enabled = false;
  const auto ours = MultiMetricLoss(o).Compute(Inputs(s, s.depth, &features));
  o.feature.release_layer22_intrinsics = true;
  const auto release = MultiMetricLoss(o).Compute(Inputs(s, s.depth, &features));
  for (size_t l = 0; l < 3; ++l) {
    // Exact features at the true depth: only the bilinear interpolation error remains.
    EXPECT_LT(ours.feature_per_layer[l].item<double>(), 0.03) << ours.feature_layers[l];
  }
  // The release's K/4 for the 1/8 layer misplaces the samples.
  EXPECT_GT(release.feature_per_layer[2].item<double>(),
            3 * ours.feature_per_layer[2].item<double>());
  EXPECT_NEAR(
      release.feature_per_layer[0].item<double>(), ours.feature_per_layer[0].item<double>(), 1e-7);
  // Each feature layer is minimised at the true depth too.
  for (double f : {0.95, 1.05}) {
    o.feature.release_layer22_intrinsics = false;
    const auto off = MultiMetricLoss(o).Compute(Inputs(s, s.depth * f, &features));
    for (size_t l = 0; l < 3; ++l) {
      EXPECT_LT(ours.feature_per_layer[l].item<double>(), off.feature_per_layer[l].item<double>());
    }
  }
}

// The loss's warp of `depth` on the 1/4 grid from view 0 into view 1 of `s`.
geometry::DepthWarp StereoWarp(const Scene& s, const at::Tensor& depth) {
  return geometry::WarpByDepth(
      depth,
      geometry::ScaleIntrinsics(s.intrinsics.select(1, 0), 0.25),
      geometry::ScaleIntrinsics(s.intrinsics.select(1, 1), 0.25),
      geometry::RelativeTransform(s.extrinsics.select(1, 1), s.extrinsics.select(1, 0)),
      kH / 4,
      kW / 4,
      1e-6);
}

TEST(MultiMetricLoss, MasksExcludeOutOfViewPixels) {
  const Scene& s = StereoScene();
  const MultiMetricLoss loss(PixelOnly());
  const auto base = loss.Compute(Inputs(s, s.depth));
  // The source camera sits to the right and looks slightly left: reference pixels near the left
  // border project outside it. Changing the reference there must not change the loss.
  const auto proj = StereoWarp(s, s.depth);
  const auto invalid = proj.valid.logical_not();
  const int64_t n_invalid = invalid.sum().item<int64_t>();
  ASSERT_GT(n_invalid, 10);
  ASSERT_LT(n_invalid, invalid.numel() / 2);
  // Out-of-view pixels must have projections outside [0, w - 1] x [0, h - 1].
  const auto x = proj.pixels.select(-1, 0), y = proj.pixels.select(-1, 1);
  const auto outside = (x < 0) | (x > kW / 4 - 1) | (y < 0) | (y > kH / 4 - 1);
  EXPECT_TRUE(at::equal(invalid, outside));

  Scene changed = s;
  changed.images = s.images.clone();
  // Image pixels of invalid grid pixels, 3 grid columns away from any valid one.
  const auto far =
      at::max_pool2d(proj.valid.to(at::kFloat).unsqueeze(1), {7, 7}, {1, 1}, {3, 3}).squeeze(1) <
      0.5;  // (1, h, w)
  ASSERT_GT(far.sum().item<int64_t>(), 0);
  const auto far_full = far.repeat_interleave(4, 1).repeat_interleave(4, 2);  // (1, H, W)
  changed.images.select(1, 0).masked_fill_(far_full.unsqueeze(1).expand({1, 3, kH, kW}), 0.9);
  LossOptions o = PixelOnly();
  o.smooth.enabled = false;  // smoothness sees every reference pixel by design
  const auto a = MultiMetricLoss(o).Compute(Inputs(s, s.depth));
  const auto b = MultiMetricLoss(o).Compute(Inputs(changed, s.depth));
  EXPECT_NEAR(a.photo.item<double>(), b.photo.item<double>(), 1e-7);
  EXPECT_NEAR(a.ssim.item<double>(), b.ssim.item<double>(), 1e-7);
  // ...whereas a change inside the view does change it.
  changed.images.select(1, 0).add_(0.1);
  const auto c = MultiMetricLoss(o).Compute(Inputs(changed, s.depth));
  EXPECT_GT(c.photo.item<double>(), a.photo.item<double>() + 1e-3);
  EXPECT_LT(base.valid_fraction.item<double>(), 1.0);
}

TEST(MultiMetricLoss, NonPositiveDepthIsMasked) {
  const Scene& s = StereoScene();
  auto depth = s.depth.clone();
  depth.narrow(2, 10, 5).fill_(-1.0);
  const auto proj = StereoWarp(s, depth);
  EXPECT_FALSE(proj.valid.narrow(2, 10, 5).any().item<bool>());
  const auto r = MultiMetricLoss(PixelOnly()).Compute(Inputs(s, depth));
  EXPECT_TRUE(std::isfinite(r.total.item<double>()));
}

TEST(MultiMetricLoss, GradientsFlowToDepthAndMatchFiniteDifferences) {
  const Scene& s = StereoScene();
  const auto features = RenderedFeatures(s, {8, 15, 22});
  const MultiMetricLoss loss{LossOptions()};
  // d/da L(a * depth) at a = 1.03 by autograd and by central differences.
  auto depth = (s.depth * 1.03).requires_grad_(true);
  auto r = loss.Compute(Inputs(s, depth, &features));
  r.total.backward();
  const auto grad = depth.grad();
  ASSERT_TRUE(grad.defined());
  EXPECT_TRUE(grad.isfinite().all().item<bool>());
  EXPECT_GT(grad.abs().sum().item<double>(), 0.0);
  const double analytic = (grad * s.depth).sum().item<double>();
  torch::NoGradGuard no_grad;
  const double eps = 1e-3;
  const double plus =
      loss.Compute(Inputs(s, s.depth * (1.03 + eps), &features)).total.item<double>();
  const double minus =
      loss.Compute(Inputs(s, s.depth * (1.03 - eps), &features)).total.item<double>();
  const double numeric = (plus - minus) / (2 * eps);
  EXPECT_GT(analytic, 0.0);  // too far: the loss grows with depth
  EXPECT_NEAR(analytic, numeric, 0.05 * std::abs(numeric) + 1e-4);
}

TEST(MultiMetricLoss, RejectsInconsistentInputs) {
  const Scene& s = StereoScene();
  const MultiMetricLoss loss{LossOptions()};
  EXPECT_THROW(loss.Compute(Inputs(s, s.depth)), InvalidArgument);  // features missing
  const MultiMetricLoss pixel(PixelOnly());
  EXPECT_THROW(pixel.Compute(Inputs(s, s.depth.narrow(1, 0, 5))), InvalidArgument);
  auto in = Inputs(s, s.depth);
  in.intrinsics = s.intrinsics.select(1, 0);
  EXPECT_THROW(pixel.Compute(in), InvalidArgument);
  LossOptions sup = PixelOnly();
  sup.supervised.enabled = true;
  EXPECT_THROW(MultiMetricLoss(sup).Compute(Inputs(s, s.depth)), InvalidArgument);
}

TEST(MultiMetricLoss, CudaMatchesCpu) {
  if (!testing::CudaAvailable()) GTEST_SKIP() << "no CUDA device";
  const Scene& s = StereoScene();
  const auto features = RenderedFeatures(s, {8, 15, 22});
  VggFeatures cuda_features = features;
  for (auto& m : cuda_features.maps) m = m.to(at::kCUDA);
  LossInputs cuda_in;
  cuda_in.images = s.images.to(at::kCUDA);
  cuda_in.intrinsics = s.intrinsics.to(at::kCUDA);
  cuda_in.extrinsics = s.extrinsics.to(at::kCUDA);
  cuda_in.depth = (s.depth * 1.02).to(at::kCUDA);
  cuda_in.features = &cuda_features;
  const MultiMetricLoss loss{LossOptions()};
  const auto cpu = loss.Compute(Inputs(s, s.depth * 1.02, &features)).Scalars();
  const auto gpu = loss.Compute(cuda_in).Scalars();
  ASSERT_EQ(cpu.size(), gpu.size());
  for (size_t i = 0; i < cpu.size(); ++i) {
    EXPECT_NEAR(cpu[i].second, gpu[i].second, 1e-4 * (1 + std::abs(cpu[i].second))) << cpu[i].first;
  }
}

TEST(SupervisedDepthLoss, IsTheMeanAbsoluteErrorOverTheMask) {
  const auto gt = at::full({2, 4, 5}, 500.0f);
  auto depth = gt + 2.0;
  depth.select(0, 1).fill_(1000.0);  // masked out below
  auto mask = at::ones({2, 4, 5}, at::kBool);
  mask.select(0, 1).fill_(false);
  EXPECT_NEAR(SupervisedDepthLoss(depth, gt, mask, Penalty::kL1).item<double>(), 2.0, 1e-6);
  EXPECT_NEAR(SupervisedDepthLoss(depth, gt, mask, Penalty::kSmoothL1).item<double>(), 1.5, 1e-6);
  EXPECT_EQ(SupervisedDepthLoss(depth, gt, at::zeros_like(mask), Penalty::kL1).item<double>(), 0.0);

  const Scene& s = StereoScene();
  LossOptions o;
  o.photo.enabled = o.ssim.enabled = o.smooth.enabled = o.feature.enabled = false;
  o.supervised.enabled = true;
  auto in = Inputs(s, s.depth + 0.25);
  in.depth_gt = s.depth;
  const auto r = MultiMetricLoss(o).Compute(in);
  EXPECT_NEAR(r.total.item<double>(), 0.25, 1e-6);
}

TEST(Ssim, MatchesADirectPerWindowComputation) {
  const int64_t h = 9;
  const int64_t w = 13;
  const auto x = at::rand({1, 2, h, w}, at::kDouble);
  const auto y = (x + 0.2 * at::rand({1, 2, h, w}, at::kDouble)).clamp(0, 1);
  auto mask = at::ones({1, 1, h, w}, at::kDouble);
  mask.index_put_({0, 0, 3, 4}, 0.0);
  mask.narrow(3, 11, 2).fill_(0.0);
  const double c1 = 1e-4;
  const double c2 = 9e-4;
  for (auto window : {SsimWindow::kGaussian11, SsimWindow::kBox3}) {
    const auto s = MaskedSsimMap(x, y, mask, window, c1, c2);
    const auto kernel = SsimWindowKernel(window, at::kDouble);
    EXPECT_NEAR(kernel.sum().item<double>(), 1.0, 1e-12);
    const int64_t k = kernel.size(0);
    const int64_t r = k / 2;
    const auto xa = x.accessor<double, 4>();
    const auto ya = y.accessor<double, 4>();
    const auto ma = mask.accessor<double, 4>();
    const auto ka = kernel.accessor<double, 2>();
    for (int64_t c = 0; c < 2; ++c) {
      for (int64_t i : {0L, 4L, 8L}) {
        for (int64_t j : {0L, 3L, 6L, 10L}) {
          double sw = 0, sx = 0, sy = 0, sxx = 0, syy = 0, sxy = 0;
          for (int64_t di = -r; di <= r; ++di) {
            for (int64_t dj = -r; dj <= r; ++dj) {
              const int64_t ii = i + di;
              const int64_t jj = j + dj;
              if (ii < 0 || ii >= h || jj < 0 || jj >= w || ma[0][0][ii][jj] == 0) continue;
              const double g = ka[di + r][dj + r];
              const double a = xa[0][c][ii][jj];
              const double b = ya[0][c][ii][jj];
              sw += g;
              sx += g * a;
              sy += g * b;
              sxx += g * a * a;
              syy += g * b * b;
              sxy += g * a * b;
            }
          }
          const double mx = sx / sw, my = sy / sw;
          const double vx = sxx / sw - mx * mx, vy = syy / sw - my * my, cxy = sxy / sw - mx * my;
          const double expected =
              ((2 * mx * my + c1) * (2 * cxy + c2)) / ((mx * mx + my * my + c1) * (vx + vy + c2));
          EXPECT_NEAR(s[0][c][i][j].item<double>(), expected, 1e-9) << c << " " << i << " " << j;
        }
      }
    }
  }
}

TEST(Ssim, IdenticalImagesGiveZeroLossInBothModes) {
  const auto x = at::rand({2, 3, 10, 12});
  const auto valid = (at::rand({2, 1, 10, 12}) > 0.2).to(at::kFloat);
  for (auto mode : {SsimMode::kWindowed, SsimMode::kReleaseStrip}) {
    SsimOptions o;
    o.mode = mode;
    EXPECT_NEAR(SsimLoss(x, x, valid, o).item<double>(), 0.0, 1e-5);
    EXPECT_GT(SsimLoss(x, at::rand_like(x), valid, o).item<double>(), 0.05);
  }
}

TEST(Smoothness, LinearRampHasFirstOrderOnly) {
  const int64_t h = 12;
  const int64_t w = 15;
  const auto u = at::arange(w, at::kFloat).view({1, 1, w}).expand({2, h, w});
  const auto v = at::arange(h, at::kFloat).view({1, h, 1}).expand({2, h, w});
  const auto depth = 500.0 + 3.0 * u - 2.0 * v;
  const auto flat_image = at::full({2, 3, h, w}, 0.5f);
  const auto s = SmoothnessLoss(depth, flat_image, 0.5, 0.5);
  EXPECT_NEAR(s.first.item<double>(), 5.0, 1e-4);  // |3| + |-2| with unit edge weights
  EXPECT_NEAR(s.second.item<double>(), 0.0, 1e-4);
  // Image edges lower the weights: exp(-0.5 * |dI|) < 1.
  const auto textured = at::rand({2, 3, h, w});
  const auto t = SmoothnessLoss(depth, textured, 0.5, 0.5);
  EXPECT_LT(t.first.item<double>(), 5.0);
  EXPECT_GT(t.first.item<double>(), 5.0 * std::exp(-0.5));
  // A parabola has a constant second difference of 2 * 0.5 = 1 along x.
  const auto parabola = 0.5 * u * u;
  EXPECT_NEAR(SmoothnessLoss(parabola, flat_image, 0.5, 0.5).second.item<double>(), 1.0, 1e-4);
}

TEST(Reproject, ResampleAlignedFollowsThePixelCentreConvention) {
  const auto map = at::arange(20, at::kFloat).view({1, 1, 4, 5});  // value = 5 * row + col
  const auto up = ResampleAligned(map, 8, 10, 0.5);
  EXPECT_NEAR(up[0][0][3][3].item<double>(), 5 * 1.5 + 1.5, 1e-6);
  EXPECT_NEAR(up[0][0][7][9].item<double>(), 5 * 3 + 4, 1e-6);  // clamped at the border
  const auto down = ResampleAligned(map, 2, 2, 2.0);
  EXPECT_NEAR(down[0][0][1][1].item<double>(), 5 * 2 + 2, 1e-6);
}

TEST(ColourAtGrid, SamplesTheDocumentedPixels) {
  const auto images = at::arange(2 * 3 * 8 * 12, at::kFloat).view({1, 2, 3, 8, 12});
  const auto g0 = ColourAtGrid(images, ColourGrid::kOffset0);
  const auto g1 = ColourAtGrid(images, ColourGrid::kReleaseOffset1);
  ASSERT_EQ(g0.sizes(), (at::IntArrayRef{1, 2, 3, 2, 3}));
  EXPECT_EQ(g0[0][1][2][1][2].item<float>(), images[0][1][2][4][8].item<float>());
  EXPECT_EQ(g1[0][1][2][1][2].item<float>(), images[0][1][2][5][9].item<float>());
}

}  // namespace
}  // namespace m3vs::loss
