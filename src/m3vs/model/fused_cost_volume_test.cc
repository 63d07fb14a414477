#include "m3vs/model/fused_cost_volume.h"

#include <ATen/ATen.h>
#include <ATen/Parallel.h>
#include <c10/core/GradMode.h>
#include <c10/core/InferenceMode.h>

#include <cmath>
#include <iostream>
#include <string>
#include <utility>
#include <vector>

#include "m3vs/geometry/camera.h"
#include "m3vs/geometry/homography_warp.h"
#include "m3vs/model/cost_volume.h"
#include "m3vs/util/errors.h"

#include "tests/testing.h"

namespace m3vs::model {
namespace {

// (3, 3) double rotation R = Rz(c) Ry(b) Rx(a).
at::Tensor Rotation(double a, double b, double c) {
  auto rx =
      at::tensor({1.0, 0.0, 0.0, 0.0, std::cos(a), -std::sin(a), 0.0, std::sin(a), std::cos(a)},
                 at::kDouble)
          .view({3, 3});
  auto ry =
      at::tensor({std::cos(b), 0.0, std::sin(b), 0.0, 1.0, 0.0, -std::sin(b), 0.0, std::cos(b)},
                 at::kDouble)
          .view({3, 3});
  auto rz =
      at::tensor({std::cos(c), -std::sin(c), 0.0, std::sin(c), std::cos(c), 0.0, 0.0, 0.0, 1.0},
                 at::kDouble)
          .view({3, 3});
  return at::matmul(rz, at::matmul(ry, rx));
}

at::Tensor Rigid(const at::Tensor& r, std::vector<double> t) {
  auto e = at::eye(4, at::kDouble);
  e.narrow(0, 0, 3).narrow(1, 0, 3).copy_(r);
  e.narrow(0, 0, 3).select(1, 3).copy_(at::tensor(t, at::kDouble));
  return e;
}

struct Rig {
  at::Tensor features, intrinsics, extrinsics, depth_values;  // double; cast per test
};

// A random 3-camera rig on a hf x wf feature grid: the reference at a random world pose, source 1
// shifted sideways (the near planes fall partly outside it) and source 2 moved 0.5 forward and
// turned by 0.5 rad, so on the plane at depth 0.7 its z changes sign across the image (samples
// behind the camera, and huge coordinates next to z = 0).
double MaxAbsDiff(const at::Tensor& a, const at::Tensor& b) {
  return (a.to(at::kDouble) - b.to(at::kDouble)).abs().max().item<double>();
}

Rig MakeRig(int64_t b, int64_t c, int64_t hf, int64_t wf) {
  Rig rig;
  rig.features = at::rand({b, 3, c, hf, wf}, at::kDouble);
  std::vector<at::Tensor> ks, es;
  for (int64_t i = 0; i < b; ++i) {
    auto n = at::randn({12}, at::kDouble) * 0.01;
    auto q = [&](int64_t j) { return n[j].item<double>(); };
    auto world = Rigid(Rotation(0.3 + q(0), -0.2, 0.1), {0.5, -0.2, 1.0});
    std::vector<at::Tensor> rel = {
        at::eye(4, at::kDouble),
        Rigid(Rotation(0.02 + q(1), -0.08 + q(2), 0.01), {-0.4 + q(3), 0.05, 0.1 + q(4)}),
        Rigid(Rotation(-0.03, 0.5 + q(5), -0.02 + q(6)), {q(7), -0.1, -0.5})};
    for (int64_t v = 0; v < 3; ++v) {
      es.push_back(at::matmul(rel[v], world));
      const double f = 0.9 * wf * (1.0 + q(8 + v % 3));
      ks.push_back(
          at::tensor(
              {f, 0.0, (wf - 1) / 2.0 + q(11) * 50, 0.0, f * 1.02, (hf - 1) / 2.0, 0.0, 0.0, 1.0},
              at::kDouble)
              .view({3, 3}));
    }
  }
  rig.intrinsics = at::stack(ks).view({b, 3, 3, 3});
  rig.extrinsics = at::stack(es).view({b, 3, 4, 4});
  auto planes = at::tensor({0.7, 0.8, 1.5, 2.2, 3.0, 4.5}, at::kDouble);
  rig.depth_values = planes.view({1, -1}) + at::rand({b, 1}, at::kDouble) * 0.01;
  return rig;
}

at::Tensor Volume(const Rig& rig,
                  const at::Tensor& features,
                  CostVolumeKernel kernel,
                  geometry::PixelWindow window = {}) {
  CostVolumeOptions options;
  options.kernel = kernel;
  options.window = window;
  const auto t = features.scalar_type() == at::kDouble ? at::kDouble : at::kFloat;
  return VarianceCostVolume(
      features, rig.intrinsics.to(t), rig.extrinsics.to(t), rig.depth_values.to(t), options);
}

const geometry::PixelWindow kSubWindow{3, 5, 14, 9};

TEST(FusedCostVolumeTest, RigHasSamplesBehindAndOutsideTheSource) {
  auto rig = MakeRig(1, 1, 20, 24);
  auto ref_k = rig.intrinsics.select(1, 0), ref_e = rig.extrinsics.select(1, 0);
  auto nonzero = [&](int64_t v, int64_t plane) {
    auto warp = geometry::HomographyWarp(rig.features.select(1, v),
                                         rig.intrinsics.select(1, v),
                                         rig.extrinsics.select(1, v),
                                         ref_k,
                                         ref_e,
                                         rig.depth_values);
    return warp.select(2, plane).ne(0).to(at::kDouble).mean().item<double>();
  };
  // Depth 0.7 in view 2: part of the plane is behind the camera, part is seen.
  auto points = geometry::DepthToCameraPoints(
      at::full({1, 20, 24}, rig.depth_values[0][0].item<double>(), at::kDouble), ref_k);
  auto src = geometry::TransformPoints(
      geometry::RelativeTransform(rig.extrinsics.select(1, 2), ref_e), points.view({1, 3, -1}));
  auto behind = src.select(1, 2).le(geometry::kMinDepth).to(at::kDouble).mean().item<double>();
  EXPECT_GT(behind, 0.05);
  EXPECT_LT(behind, 0.5);
  EXPECT_GT(nonzero(2, 0), 0.02);
  // Depth 0.8 in view 1: partly outside the source.
  EXPECT_GT(nonzero(1, 1), 0.1);
  EXPECT_LT(nonzero(1, 1), 0.9);
}

TEST(FusedCostVolumeTest, ForwardEqualsAtenPathFloat64) {
  auto rig = MakeRig(2, 12, 20, 24);
  for (const auto& win : {geometry::PixelWindow{}, kSubWindow}) {
    auto fused = Volume(rig, rig.features, CostVolumeKernel::kFused, win);
    auto aten = Volume(rig, rig.features, CostVolumeKernel::kAten, win);
    ASSERT_EQ(fused.scalar_type(), at::kDouble);
    ASSERT_EQ(fused.sizes(), aten.sizes());
    EXPECT_ALLCLOSE(fused, aten, 1e-10, 1e-12);
  }
  // The sub-window is the crop of the whole volume.
  auto whole = Volume(rig, rig.features, CostVolumeKernel::kFused);
  auto part = Volume(rig, rig.features, CostVolumeKernel::kFused, kSubWindow);
  EXPECT_ALLCLOSE(part, whole.narrow(3, 5, 9).narrow(4, 3, 14), 1e-12, 1e-14);
}

// 16 and 32 channels: the fixed-channel kernel, its rows transposed in 8 x 8 tiles (plus the
// columns left over in the 14-wide sub-window); 12 channels: the generic kernel, element by
// element. 72 columns: the fixed kernel's rows run in chunks of 64 columns (64 + 8).
TEST(FusedCostVolumeTest, ForwardEqualsAtenPathFloat32) {
  for (auto [channels, width] :
       {std::pair<int64_t, int64_t>{12, 24}, {16, 24}, {16, 72}, {32, 24}, {32, 40}}) {
    SCOPED_TRACE(std::to_string(channels) + " channels, width " + std::to_string(width));
    auto rig = MakeRig(2, channels, 20, width);
    auto features = rig.features.to(at::kFloat);
    for (const auto& win : {geometry::PixelWindow{}, kSubWindow}) {
      auto fused = Volume(rig, features, CostVolumeKernel::kFused, win);
      ASSERT_EQ(fused.scalar_type(), at::kFloat);
      // Both compute their geometry in float32 (rounded differently): against the float64
      // reference, the fused kernel is no further off than the ATen float32 path.
      auto aten = Volume(rig, features, CostVolumeKernel::kAten, win);
      EXPECT_ALLCLOSE(fused, aten, 1e-5, 1e-5);
      auto exact = Volume(rig, rig.features, CostVolumeKernel::kAten, win);
      EXPECT_LE(MaxAbsDiff(fused, exact), MaxAbsDiff(aten, exact));
    }
    // kAuto picks the fused kernel for CPU float tensors.
    EXPECT_TRUE(at::equal(Volume(rig, features, CostVolumeKernel::kAuto),
                          Volume(rig, features, CostVolumeKernel::kFused)));
  }
}

TEST(FusedCostVolumeTest, ForwardBFloat16MatchesFloatOfTheSameInputs) {
  // Computed in float from the same values and rounded once: each output is a correct bf16
  // rounding of the float kernel's output (within half a bf16 step; float rounding may tip a
  // near-tie either way). 16 channels take the tiled transpose, 12 the element loop.
  for (int64_t channels : {12, 16, 32}) {
    auto r = MakeRig(1, channels, 20, 24);
    auto bf16 = r.features.to(at::kBFloat16);
    for (const auto& win : {geometry::PixelWindow{}, kSubWindow}) {
      auto x = Volume(r, bf16.to(at::kFloat), CostVolumeKernel::kFused, win).to(at::kDouble);
      auto got = Volume(r, bf16, CostVolumeKernel::kFused, win);
      ASSERT_EQ(got.scalar_type(), at::kBFloat16);
      auto excess = (got.to(at::kDouble) - x).abs() - x.abs() * std::ldexp(1.0, -8);
      EXPECT_LE(excess.max().item<double>(), 1e-12) << channels;
      const auto ties = got.ne(x.to(at::kFloat).to(at::kBFloat16)).sum().item<int64_t>();
      EXPECT_LE(ties * 1000, got.numel()) << channels;
    }
  }
  auto rig = MakeRig(1, 12, 20, 24);
  auto bf16 = rig.features.to(at::kBFloat16);
  auto fused = Volume(rig, bf16, CostVolumeKernel::kFused, kSubWindow);
  ASSERT_EQ(fused.scalar_type(), at::kBFloat16);
  // Computed in float from the same bf16 inputs: only the output rounding differs.
  auto exact = Volume(rig, bf16.to(at::kDouble), CostVolumeKernel::kAten, kSubWindow);
  EXPECT_ALLCLOSE(fused, exact, 8e-3, 1e-5);
  EXPECT_LT((fused.to(at::kDouble) - exact).abs().mean().item<double>(), 1e-3);
  // The ATen bf16 path (where grid_sampler has a bf16 CPU kernel: not in LibTorch 1.13) rounds
  // in bf16 at every step, its sampling grid included: only a loose match.
  try {
    auto aten = Volume(rig, bf16, CostVolumeKernel::kAten, kSubWindow).to(at::kDouble);
    EXPECT_LT((aten - exact).abs().mean().item<double>(), 0.03);
  } catch (const c10::Error&) {
    std::cout << "[ INFO ] ATen path has no bf16 CPU grid_sampler in this LibTorch\n";
  }
}

// Prepared once, the features give every depth slab exactly what the plain call gives.
// Prepared features give the same slabs; written into a depth slab of a larger buffer (a view
// with strided channels and planes) the same values again, and nothing outside the view changes.
TEST(FusedCostVolumeTest, PreparedFeaturesGiveTheSameSlabsAlsoIntoAView) {
  auto rig = MakeRig(1, 16, 20, 24);
  for (auto dtype : {at::kDouble, at::kFloat, at::kBFloat16}) {
    auto features = rig.features.to(dtype);
    const auto t = dtype == at::kDouble ? at::kDouble : at::kFloat;
    auto k = rig.intrinsics.to(t), e = rig.extrinsics.to(t), dv = rig.depth_values.to(t);
    const auto prepared = PrepareFusedFeatures(features);
    for (int64_t d0 : {0, 2, 5}) {
      auto slab = dv.narrow(1, d0, 1);
      EXPECT_TRUE(at::equal(FusedVarianceCostVolume(prepared, k, e, slab, kSubWindow),
                            FusedVarianceCostVolume(features, k, e, slab, kSubWindow)))
          << c10::toString(dtype) << " plane " << d0;
    }
    const auto win = kSubWindow.Resolve(features.size(3), features.size(4));
    const int64_t c = features.size(2), d = dv.size(1);
    auto buffer = at::full({1, c, d + 3, win.height, win.width}, 7.0, features.options());
    auto out = buffer.narrow(2, 2, d);
    ASSERT_FALSE(out.is_contiguous());
    c10::NoGradGuard no_grad;
    FusedVarianceCostVolumeInto(prepared, k, e, dv, kSubWindow, out);
    EXPECT_TRUE(at::equal(out, FusedVarianceCostVolume(prepared, k, e, dv, kSubWindow)))
        << c10::toString(dtype);
    EXPECT_TRUE(at::equal(buffer.narrow(2, 0, 2), at::full_like(buffer.narrow(2, 0, 2), 7.0)));
    EXPECT_TRUE(at::equal(buffer.narrow(2, d + 2, 1), at::full_like(buffer.narrow(2, 0, 1), 7.0)));
    auto wrong_rows = at::empty({1, c, d, win.width, win.height}, features.options())
                          .transpose(3, 4);  // (h, w) sizes, rows not contiguous
    EXPECT_THROW(FusedVarianceCostVolumeInto(prepared, k, e, dv, kSubWindow, wrong_rows),
                 InvalidArgument);
    auto wrong_dtype = at::empty_like(out, out.options().dtype(at::kHalf));
    EXPECT_THROW(FusedVarianceCostVolumeInto(prepared, k, e, dv, kSubWindow, wrong_dtype),
                 InvalidArgument);
  }
  auto x = rig.features.to(at::kFloat).requires_grad_();
  const auto prepared = PrepareFusedFeatures(x);
  EXPECT_THROW(FusedVarianceCostVolume(prepared,
                                       rig.intrinsics.to(at::kFloat),
                                       rig.extrinsics.to(at::kFloat),
                                       rig.depth_values.to(at::kFloat)),
               InvalidArgument);
}

// Gradient of sum(volume * upstream) w.r.t. the features.
at::Tensor FeatureGradient(const Rig& rig,
                           const at::Tensor& features,
                           const at::Tensor& upstream,
                           CostVolumeKernel kernel,
                           geometry::PixelWindow window) {
  auto x = features.detach().clone().set_requires_grad(true);
  auto volume = Volume(rig, x, kernel, window);
  (volume * upstream.to(volume.scalar_type())).sum().backward();
  return x.grad();
}

TEST(FusedCostVolumeTest, GradientEqualsAtenPathFloat64) {
  auto rig = MakeRig(2, 12, 20, 24);
  for (const auto& win : {geometry::PixelWindow{}, kSubWindow}) {
    auto shape = Volume(rig, rig.features, CostVolumeKernel::kAten, win).sizes().vec();
    auto upstream = at::randn(shape, at::kDouble);
    auto fused = FeatureGradient(rig, rig.features, upstream, CostVolumeKernel::kFused, win);
    auto aten = FeatureGradient(rig, rig.features, upstream, CostVolumeKernel::kAten, win);
    ASSERT_TRUE(fused.defined());
    EXPECT_GT(fused.abs().max().item<double>(), 0.1);
    EXPECT_ALLCLOSE(fused, aten, 1e-10, 1e-12);
  }
}

TEST(FusedCostVolumeTest, GradientFloat32AndBFloat16) {
  auto rig = MakeRig(1, 12, 20, 24);
  auto upstream = at::randn({1, 12, 6, 20, 24}, at::kDouble);
  auto exact = FeatureGradient(rig, rig.features, upstream, CostVolumeKernel::kAten, {});
  auto fp32 =
      FeatureGradient(rig, rig.features.to(at::kFloat), upstream, CostVolumeKernel::kFused, {});
  ASSERT_EQ(fp32.scalar_type(), at::kFloat);
  EXPECT_ALLCLOSE(fp32, exact, 1e-4, 1e-5);
  auto bf16_in = rig.features.to(at::kBFloat16);
  auto bf16 = FeatureGradient(rig, bf16_in, upstream, CostVolumeKernel::kFused, {});
  ASSERT_EQ(bf16.scalar_type(), at::kBFloat16);
  auto exact_bf16 =
      FeatureGradient(rig, bf16_in.to(at::kDouble), upstream, CostVolumeKernel::kAten, {});
  EXPECT_ALLCLOSE(bf16, exact_bf16, 1e-2, 1e-2);
}

// 16 and 32 channels: the fixed-channel backward (the upstream gradient transposed in 8 x 8
// tiles, plus the 6 columns left over in the 14-wide sub-window), float32 and bfloat16; 72
// columns: rows in chunks of 64 + 8.
TEST(FusedCostVolumeTest, GradientFixedChannelsEqualsAtenPath) {
  for (auto [channels, width] : {std::pair<int64_t, int64_t>{16, 40}, {32, 72}}) {
    auto rig = MakeRig(1, channels, 20, width);
    for (const auto& win : {geometry::PixelWindow{}, kSubWindow}) {
      SCOPED_TRACE(std::to_string(channels) + " channels, window width " +
                   std::to_string(win.width));
      auto shape = Volume(rig, rig.features, CostVolumeKernel::kAten, win).sizes().vec();
      auto upstream = at::randn(shape, at::kDouble);
      auto exact = FeatureGradient(rig, rig.features, upstream, CostVolumeKernel::kAten, win);
      auto fp32 = FeatureGradient(
          rig, rig.features.to(at::kFloat), upstream, CostVolumeKernel::kFused, win);
      ASSERT_EQ(fp32.scalar_type(), at::kFloat);
      EXPECT_GT(fp32.abs().max().item<double>(), 0.1);
      EXPECT_ALLCLOSE(fp32, exact, 1e-4, 1e-5);
      auto bf16_in = rig.features.to(at::kBFloat16);
      auto bf16 = FeatureGradient(rig, bf16_in, upstream, CostVolumeKernel::kFused, win);
      auto exact_bf16 =
          FeatureGradient(rig, bf16_in.to(at::kDouble), upstream, CostVolumeKernel::kAten, win);
      EXPECT_ALLCLOSE(bf16, exact_bf16, 1e-2, 1e-2);
      // The bf16 upstream gradient is read as it is: the same float32 computation as from its
      // float32 copy, bit for bit.
      auto from_float = FeatureGradient(rig,
                                        bf16_in.to(at::kFloat),
                                        upstream.to(at::kBFloat16).to(at::kDouble),
                                        CostVolumeKernel::kFused,
                                        win);
      EXPECT_TRUE(at::equal(bf16, from_float.to(at::kBFloat16)));
    }
  }
}

// Restores the intra-op thread count on scope exit.
struct ThreadsGuard {
  int saved = at::get_num_threads();
  ~ThreadsGuard() { at::set_num_threads(saved); }
};

TEST(FusedCostVolumeTest, MultiThreadedEqualsOneThread) {
  auto rig = MakeRig(1, 8, 16, 20);
  auto upstream = at::randn({1, 8, 6, 16, 20}, at::kDouble);
  ThreadsGuard guard;
  at::set_num_threads(1);
  auto volume1 = Volume(rig, rig.features, CostVolumeKernel::kFused);
  auto grad1 = FeatureGradient(rig, rig.features, upstream, CostVolumeKernel::kFused, {});
  at::set_num_threads(3);  // three gradient buffers, reduced at the end
  EXPECT_TRUE(at::equal(Volume(rig, rig.features, CostVolumeKernel::kFused), volume1));
  EXPECT_ALLCLOSE(FeatureGradient(rig, rig.features, upstream, CostVolumeKernel::kFused, {}),
                  grad1,
                  1e-12,
                  1e-14);
}

TEST(FusedCostVolumeTest, GradModeDisabledGivesTheSameResult) {
  auto rig = MakeRig(1, 8, 16, 20);
  auto features = rig.features.to(at::kFloat).set_requires_grad(true);
  auto with_grad = Volume(rig, features, CostVolumeKernel::kFused);
  EXPECT_TRUE(with_grad.requires_grad());
  at::Tensor no_grad, inference;
  {
    c10::NoGradGuard guard;
    no_grad = Volume(rig, features, CostVolumeKernel::kFused);
  }
  {
    c10::InferenceMode guard;
    inference = Volume(rig, features, CostVolumeKernel::kFused);
  }
  EXPECT_FALSE(no_grad.requires_grad());
  EXPECT_TRUE(at::equal(with_grad.detach(), no_grad));
  EXPECT_TRUE(at::equal(with_grad.detach(), inference));
}

// 5 channels in float64 (the generic kernel) and 16 in float32 (the fixed-channel one).
TEST(FusedCostVolumeTest, TwoAndFourViews) {
  auto rig = MakeRig(1, 5, 16, 20);
  for (int64_t v : {2, 4}) {
    Rig r = rig;
    auto idx = at::tensor(v == 2 ? std::vector<int64_t>{0, 1} : std::vector<int64_t>{0, 1, 2, 1});
    r.features = at::rand({1, v, 5, 16, 20}, at::kDouble);
    r.intrinsics = rig.intrinsics.index_select(1, idx);
    r.extrinsics = rig.extrinsics.index_select(1, idx);
    EXPECT_ALLCLOSE(Volume(r, r.features, CostVolumeKernel::kFused),
                    Volume(r, r.features, CostVolumeKernel::kAten),
                    1e-10,
                    1e-12);
    auto f16 = at::rand({1, v, 16, 16, 20}, at::kDouble);
    EXPECT_ALLCLOSE(Volume(r, f16.to(at::kFloat), CostVolumeKernel::kFused),
                    Volume(r, f16, CostVolumeKernel::kAten),
                    1e-5,
                    2e-6);
  }
}

// A volume over the 16 MB past which the output is written with non-temporal stores (32 x 6 x
// 128 x 176 floats, 17 MB): the float64 reference's values, with one thread or two, no further
// off than the ATen float32 path (both compute the geometry in float32: 1.1e-5 and 2.4e-5 here).
// The reference gets the float32 cameras the fused call gets: at this size their rounding alone
// moves samples by up to 1e-5.
TEST(FusedCostVolumeTest, LargeStreamedVolumeEqualsAtenPath) {
  auto rig = MakeRig(1, 32, 128, 176);
  auto features = rig.features.to(at::kFloat);
  ThreadsGuard guard;
  at::set_num_threads(2);
  auto fused = Volume(rig, features, CostVolumeKernel::kFused);
  ASSERT_GT(fused.numel() * 4, int64_t{16} << 20);
  Rig rounded = rig;
  for (auto* t : {&rounded.intrinsics, &rounded.extrinsics, &rounded.depth_values}) {
    *t = t->to(at::kFloat).to(at::kDouble);
  }
  auto exact = Volume(rounded, rig.features, CostVolumeKernel::kAten);
  auto aten = Volume(rig, features, CostVolumeKernel::kAten);
  EXPECT_LE(MaxAbsDiff(fused, exact), MaxAbsDiff(aten, exact));
  EXPECT_LT(MaxAbsDiff(fused, exact), 2e-5);
  at::set_num_threads(1);
  EXPECT_TRUE(at::equal(Volume(rig, features, CostVolumeKernel::kFused), fused));
}

TEST(FusedCostVolumeTest, BadInputsThrowInvalidArgument) {
  auto rig = MakeRig(1, 4, 8, 10);
  auto k = rig.intrinsics, e = rig.extrinsics, d = rig.depth_values, f = rig.features;
  EXPECT_THROW(FusedVarianceCostVolume(f.select(1, 0), k, e, d), InvalidArgument);
  EXPECT_THROW(FusedVarianceCostVolume(f.narrow(1, 0, 1), k.narrow(1, 0, 1), e.narrow(1, 0, 1), d),
               InvalidArgument);
  EXPECT_THROW(FusedVarianceCostVolume(f, k.narrow(1, 0, 2), e, d), InvalidArgument);
  EXPECT_THROW(FusedVarianceCostVolume(f, k, e.narrow(2, 0, 3), d), InvalidArgument);
  EXPECT_THROW(FusedVarianceCostVolume(f, k, e, d.view({-1})), InvalidArgument);
  EXPECT_THROW(FusedVarianceCostVolume(f, k, e, d.narrow(1, 0, 0)), InvalidArgument);
  EXPECT_THROW(FusedVarianceCostVolume(f.to(at::kInt), k, e, d), InvalidArgument);
  EXPECT_THROW(FusedVarianceCostVolume(f.to(at::kHalf), k, e, d), InvalidArgument);
  EXPECT_THROW(FusedVarianceCostVolume(f, k, e, d, {4, 0, 8, 0}), InvalidArgument);
  CostVolumeOptions fused;
  fused.kernel = CostVolumeKernel::kFused;
  EXPECT_THROW(VarianceCostVolume(f.to(at::kHalf), k, e, d, fused), InvalidArgument);
  if (testing::CudaAvailable()) {
    EXPECT_THROW(VarianceCostVolume(f.cuda(), k.cuda(), e.cuda(), d.cuda(), fused),
                 InvalidArgument);
  }
}

// The kernel is resolved once from the device and dtype; kAuto takes the fused kernel exactly
// where it accepts the features.
TEST(CostVolumeBuilderTest, ResolvesTheKernelOnce) {
  const c10::Device cpu(c10::kCPU), cuda(c10::kCUDA, 0);
  for (auto dtype : {at::kFloat, at::kDouble, at::kBFloat16}) {
    EXPECT_EQ(CostVolumeBuilder(CostVolumeKernel::kAuto, cpu, dtype).kernel(),
              CostVolumeKernel::kFused)
        << c10::toString(dtype);
    EXPECT_EQ(CostVolumeBuilder(CostVolumeKernel::kAuto, cuda, dtype).kernel(),
              CostVolumeKernel::kAten);
  }
  EXPECT_EQ(CostVolumeBuilder(CostVolumeKernel::kAuto, cpu, at::kHalf).kernel(),
            CostVolumeKernel::kAten);
  EXPECT_TRUE(CostVolumeBuilder(CostVolumeKernel::kFused, cuda, at::kFloat).fused());
  EXPECT_FALSE(CostVolumeBuilder(CostVolumeKernel::kAten, cpu, at::kFloat).fused());
  EXPECT_TRUE(CostVolumeBuilder::FusedSupports(cpu, at::kBFloat16));
  EXPECT_FALSE(CostVolumeBuilder::FusedSupports(cpu, at::kHalf));
}

// Build equals the kernel it chose; prepared features give the same volume, also converted into
// an `out` of another dtype, and a different features tensor is never served the prepared one.
TEST(CostVolumeBuilderTest, BuildMatchesTheChosenKernelPreparedOrNot) {
  auto rig = MakeRig(1, 8, 20, 24);
  auto features = rig.features.to(at::kFloat);
  auto k = rig.intrinsics.to(at::kFloat), e = rig.extrinsics.to(at::kFloat);
  auto dv = rig.depth_values.to(at::kFloat);
  c10::NoGradGuard no_grad;
  const auto fused = FusedVarianceCostVolume(features, k, e, dv, kSubWindow);
  CostVolumeBuilder aten(CostVolumeKernel::kAten, features.device(), at::kFloat);
  EXPECT_TRUE(at::equal(aten.Build(features, k, e, dv, kSubWindow, /*depth_chunk=*/2),
                        Volume(rig, features, CostVolumeKernel::kAten, kSubWindow)));
  CostVolumeBuilder builder(CostVolumeKernel::kAuto, features.device(), at::kFloat);
  EXPECT_TRUE(at::equal(builder.Build(features, k, e, dv, kSubWindow), fused));
  builder.Prepare(features);
  EXPECT_TRUE(at::equal(builder.Build(features, k, e, dv, kSubWindow), fused));
  auto out = at::empty(fused.sizes(), fused.options().dtype(at::kBFloat16));
  auto got = builder.Build(features, k, e, dv, kSubWindow, 0, out);
  EXPECT_TRUE(got.is_same(out));
  EXPECT_TRUE(at::equal(out, fused.to(at::kBFloat16)));
  auto other = features * 2;  // not the prepared tensor
  EXPECT_TRUE(at::equal(builder.Build(other, k, e, dv, kSubWindow),
                        FusedVarianceCostVolume(other, k, e, dv, kSubWindow)));
  EXPECT_THROW(builder.Build(features.select(1, 0), k, e, dv), InvalidArgument);
}

}  // namespace
}  // namespace m3vs::model
