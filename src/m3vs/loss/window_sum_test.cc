#include "m3vs/loss/window_sum.h"

#include <ATen/ATen.h>
#include <gtest/gtest.h>

#include "m3vs/util/errors.h"

#include "tests/testing.h"

namespace m3vs::loss {
namespace {

// The definition: conv2d of each plane with the outer product f f^T, zero padding k / 2.
at::Tensor Reference(const at::Tensor& t, const at::Tensor& f) {
  const int64_t k = f.size(0);
  const auto flat = t.reshape({-1, 1, t.size(-2), t.size(-1)});
  return at::conv2d(flat, at::outer(f, f).view({1, 1, k, k}), {}, 1, k / 2).view(t.sizes());
}

// Planes smaller and larger than the window, a symmetric (Gaussian-like) and an asymmetric
// factor (so that the backward's reversal matters), values and input gradients in float64.
TEST(WindowSum, EqualsTheTwoDimensionalConvolutionInValuesAndGradients) {
  at::manual_seed(6);
  for (auto sizes : {std::vector<int64_t>{2, 3, 7, 9},
                     std::vector<int64_t>{1, 1, 1, 40},
                     std::vector<int64_t>{4, 13, 16}}) {
    for (int64_t k : {3, 11}) {
      for (bool symmetric : {true, false}) {
        SCOPED_TRACE(::testing::Message() << "k " << k << " symmetric " << symmetric);
        auto f = at::rand({k}, at::kDouble);
        if (symmetric) f = f + f.flip({0});
        f = f / f.sum();
        auto t = at::randn(sizes, at::kDouble).requires_grad_();
        auto tr = t.detach().clone().requires_grad_();
        const auto got = WindowSum(t, f);
        const auto want = Reference(tr, f);
        EXPECT_ALLCLOSE(got, want, 1e-12, 1e-12);
        const auto up = at::randn(got.sizes(), at::kDouble);
        (got * up).sum().backward();
        (want * up).sum().backward();
        EXPECT_ALLCLOSE(t.grad(), tr.grad(), 1e-12, 1e-12);
      }
    }
  }
}

TEST(WindowSum, Float32AgreesAndBadFactorsAreRejected) {
  const auto t = at::randn({2, 5, 6});
  const auto f = at::full({5}, 0.2, at::kDouble);
  const auto got = WindowSum(t, f);
  EXPECT_EQ(got.scalar_type(), at::kFloat);
  EXPECT_ALLCLOSE(got.to(at::kDouble), Reference(t.to(at::kDouble), f), 1e-5, 1e-5);
  EXPECT_THROW(WindowSum(t, at::full({4}, 0.25)), InvalidArgument);
  EXPECT_THROW(WindowSum(t, f.clone().requires_grad_()), InvalidArgument);
  EXPECT_THROW(WindowSum(at::zeros({5}), f), InvalidArgument);
}

}  // namespace
}  // namespace m3vs::loss
