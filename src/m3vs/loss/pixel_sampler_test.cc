#include "m3vs/loss/pixel_sampler.h"

#include <ATen/ATen.h>
#include <gtest/gtest.h>
#include <torch/csrc/autograd/grad_mode.h>

#include <limits>

#include "m3vs/geometry/homography_warp.h"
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

}  // namespace
}  // namespace m3vs::loss
