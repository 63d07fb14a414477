#include "m3vs/loss/pixel_sampler.h"

#include <ATen/ATen.h>
#include <gtest/gtest.h>
#include <torch/csrc/autograd/grad_mode.h>

#include <limits>

#include "m3vs/geometry/homography_warp.h"
#include "m3vs/loss/pixel_loss.h"
#include "m3vs/loss/reproject.h"
#include "m3vs/util/errors.h"

#include "tests/testing.h"

namespace m3vs::loss {
namespace {

// grid_sample (bilinear, zeros, align_corners = true) at pixel positions: the reference.
at::Tensor GridSample(const at::Tensor& source, const at::Tensor& x, const at::Tensor& y) {
  const double ws = static_cast<double>(source.size(3)), hs = static_cast<double>(source.size(2));
  const auto grid = at::stack({x * (2.0 / (ws - 1)) - 1.0, y * (2.0 / (hs - 1)) - 1.0}, -1);
  return at::grid_sampler(source, grid, 0, 0, /*align_corners=*/true);
}

// A warp to pixel positions x, y (B, h, w): SampleWarped reads its pixels only.
geometry::DepthWarp WarpAt(const at::Tensor& x, const at::Tensor& y) {
  geometry::DepthWarp warp;
  warp.pixels = at::stack({x, y}, -1);
  return warp;
}

// Positions inside, on the border, at integers, and up to 2 pixels outside the 7 x 9 map.
std::pair<at::Tensor, at::Tensor> Positions(at::ScalarType t) {
  auto x = at::rand({2, 5, 6}, at::kDouble) * 12.0 - 2.0;
  auto y = at::rand({2, 5, 6}, at::kDouble) * 10.0 - 2.0;
  x[0][0][0] = 0.0, y[0][0][0] = 0.0;   // a corner, exactly
  x[0][0][1] = 8.0, y[0][0][1] = 6.0;   // the opposite corner
  x[1][2][3] = 3.0, y[1][2][3] = 4.25;  // an integer column
  return {x.to(t).requires_grad_(), y.to(t).requires_grad_()};
}

TEST(PixelSampler, EqualsGridSampleInValuesAndPositionGradients) {
  for (auto t : {at::kDouble, at::kFloat}) {
    const double tol = t == at::kDouble ? 1e-10 : 1e-4;
    auto source = at::randn({2, 5, 7, 9}, t);
    auto [x, y] = Positions(t);
    auto x_ref = x.detach().clone().requires_grad_(), y_ref = y.detach().clone().requires_grad_();
    auto out = SampleAtPixelsCpu(source, x, y);
    auto expected = GridSample(source, x_ref, y_ref);
    ASSERT_EQ(out.sizes(), (at::IntArrayRef{2, 5, 5, 6}));
    EXPECT_EQ(out.scalar_type(), t);
    EXPECT_ALLCLOSE(out, expected, tol, tol);
    auto upstream = at::randn(out.sizes(), t);
    (out * upstream).sum().backward();
    (expected * upstream).sum().backward();
    EXPECT_ALLCLOSE(x.grad(), x_ref.grad(), tol, tol);
    EXPECT_ALLCLOSE(y.grad(), y_ref.grad(), tol, tol);
    EXPECT_GT(x.grad().abs().sum().item<double>(), 0.0);
    // The loss's entry point takes this path for such a source.
    EXPECT_TRUE(PixelSamplerSupports(source));
    EXPECT_ALLCLOSE(
        SampleWarped(source, WarpAt(x.detach(), y.detach())), expected.detach(), tol, tol);
  }
}

TEST(PixelSampler, NonFinitePositionsSampleZeroWithZeroGradient) {
  auto source = at::randn({1, 3, 4, 4}, at::kDouble);
  auto x = at::full({1, 1, 2}, 1.5, at::kDouble), y = at::full({1, 1, 2}, 1.5, at::kDouble);
  x[0][0][1] = std::numeric_limits<double>::quiet_NaN();
  x.requires_grad_();
  auto out = SampleAtPixelsCpu(source, x, y);
  EXPECT_TRUE(at::equal(out.select(3, 1), at::zeros({1, 3, 1}, at::kDouble)));
  EXPECT_NE(out.select(3, 0).abs().sum().item<double>(), 0.0);
  out.sum().backward();
  EXPECT_EQ(x.grad()[0][0][1].item<double>(), 0.0);
}

TEST(PixelSampler, SourcesThatNeedGradientsGoToGridSample) {
  auto source = at::randn({1, 2, 5, 5}, at::kDouble).requires_grad_();
  auto [x, y] = Positions(at::kDouble);
  EXPECT_FALSE(PixelSamplerSupports(source));
  EXPECT_FALSE(PixelSamplerSupports(at::zeros({1, 2, 5, 5}, at::kBFloat16)));
  EXPECT_THROW(SampleAtPixelsCpu(source, x.narrow(0, 0, 1), y.narrow(0, 0, 1)), InvalidArgument);
  SampleWarped(source, WarpAt(x.narrow(0, 0, 1), y.narrow(0, 0, 1))).sum().backward();
  ASSERT_TRUE(source.grad().defined());
  EXPECT_GT(source.grad().abs().sum().item<double>(), 0.0);
  torch::NoGradGuard no_grad;  // without autograd the same source is a constant
  EXPECT_TRUE(PixelSamplerSupports(source));
  EXPECT_THROW(SampleAtPixelsCpu(source, x, y.narrow(2, 0, 3)), InvalidArgument);
}

// NCHW <-> channels-last (B, h, w, C).
at::Tensor Last(const at::Tensor& t) { return t.permute({0, 2, 3, 1}).contiguous(); }

// The fused feature term against the composition it replaces, for both penalties and both mask
// rules: C = 19 (a tail only) and 40 (two 16-channel steps and a tail), positions inside, on the
// border, outside and one NaN, and differences on both sides of SmoothL1's |d| = 1.
TEST(SampledPenaltySum, EqualsTheComposedTermInValueCountAndPositionGradients) {
  at::manual_seed(3);
  for (int64_t c : {19, 40}) {
    for (auto penalty : {Penalty::kL1, Penalty::kSmoothL1}) {
      for (bool release : {false, true}) {
        SCOPED_TRACE(::testing::Message()
                     << "C " << c << " penalty " << ToString(penalty) << " release " << release);
        const auto source = at::randn({2, c, 7, 9}, at::kDouble);
        const auto ref = at::randn({2, c, 5, 6}, at::kDouble) * 1.5;
        auto [x, y] = Positions(at::kDouble);
        {
          torch::NoGradGuard no_grad;
          x[1][4][5] = std::numeric_limits<double>::quiet_NaN();
        }
        const auto valid = at::rand({2, 5, 6}) < 0.7;
        auto x_ref = x.detach().clone().requires_grad_(),
             y_ref = y.detach().clone().requires_grad_();

        const auto fused = SampledPenaltySumCpu(
            Last(ref), Last(source), x, y, release ? at::Tensor() : valid, penalty);
        const auto sampled = SampleAtPixelsCpu(source, x_ref, y_ref);
        const auto mask =
            release ? (sampled.detach() > 0).to(at::kDouble) : valid.unsqueeze(1).to(at::kDouble);
        const auto expected_sum = (ApplyPenalty(ref - sampled, penalty) * mask).sum();
        const double expected_count =
            mask.sum().item<double>() * static_cast<double>(c / mask.size(1));

        EXPECT_NEAR(fused.sum.item<double>(), expected_sum.item<double>(), 1e-10);
        EXPECT_EQ(fused.count.item<double>(), expected_count);
        EXPECT_FALSE(fused.count.requires_grad());
        (fused.sum * 0.75).backward();
        (expected_sum * 0.75).backward();
        EXPECT_ALLCLOSE(x.grad(), x_ref.grad(), 1e-10, 1e-10);
        EXPECT_ALLCLOSE(y.grad(), y_ref.grad(), 1e-10, 1e-10);
        EXPECT_GT(x.grad().abs().sum().item<double>(), 0.0);
        EXPECT_GT(y.grad().abs().sum().item<double>(), 0.0);
        EXPECT_EQ(x.grad()[1][4][5].item<double>(), 0.0);  // the NaN position
      }
    }
  }
}

TEST(SampledPenaltySum, Float32AgreesWithFloat64) {
  at::manual_seed(4);
  const auto source = at::randn({1, 7, 9, 128}), ref = at::randn({1, 5, 6, 128});
  auto [x, y] = Positions(at::kFloat);
  const auto valid = at::ones({1, 5, 6}, at::kBool);
  const auto x1 = x.narrow(0, 0, 1), y1 = y.narrow(0, 0, 1);
  const auto f = SampledPenaltySumCpu(ref, source, x1, y1, valid, Penalty::kL1);
  const auto d = SampledPenaltySumCpu(ref.to(at::kDouble),
                                      source.to(at::kDouble),
                                      x1.to(at::kDouble),
                                      y1.to(at::kDouble),
                                      valid,
                                      Penalty::kL1);
  EXPECT_EQ(f.sum.scalar_type(), at::kFloat);
  EXPECT_NEAR(f.sum.item<double>(), d.sum.item<double>(), 1e-4 * d.sum.item<double>());
  EXPECT_EQ(f.count.item<double>(), 30.0 * 128.0);
}

TEST(SampledPenaltySum, RejectsBadShapesAndMapsThatNeedGradients) {
  const auto source = at::randn({1, 7, 9, 4}, at::kDouble),
             ref = at::randn({1, 5, 6, 4}, at::kDouble);
  const auto x = at::zeros({1, 5, 6}, at::kDouble), y = at::zeros({1, 5, 6}, at::kDouble);
  const auto valid = at::ones({1, 5, 6}, at::kBool);
  EXPECT_THROW(SampledPenaltySumCpu(ref, source.narrow(3, 0, 3), x, y, valid, Penalty::kL1),
               InvalidArgument);
  EXPECT_THROW(SampledPenaltySumCpu(ref, source, x.narrow(2, 0, 5), y, valid, Penalty::kL1),
               InvalidArgument);
  EXPECT_THROW(SampledPenaltySumCpu(ref, source, x, y, valid.to(at::kFloat), Penalty::kL1),
               InvalidArgument);
  EXPECT_THROW(SampledPenaltySumCpu(ref.to(at::kFloat), source, x, y, valid, Penalty::kL1),
               InvalidArgument);
  const auto needs_grad = source.clone().requires_grad_();
  EXPECT_THROW(SampledPenaltySumCpu(ref, needs_grad, x, y, valid, Penalty::kL1), InvalidArgument);
}

}  // namespace
}  // namespace m3vs::loss
