#include "m3vs/model/layers.h"

#include <ATen/ATen.h>
#include <torch/csrc/autograd/grad_mode.h>

#include <array>
#include <string>
#include <vector>

#include "m3vs/model/direct_conv3d.h"
#include "m3vs/util/errors.h"

#include "tests/testing.h"

namespace m3vs::model {
namespace {

// Sets random BatchNorm statistics and affine parameters, so folding is not the identity.
template <typename Bn>
void RandomizeBatchNorm(Bn& bn) {
  torch::NoGradGuard no_grad;
  bn->weight.uniform_(0.5, 1.5);
  bn->bias.uniform_(-0.5, 0.5);
  bn->running_mean.uniform_(-0.5, 0.5);
  bn->running_var.uniform_(0.5, 2.0);
}

TEST(ConvTranspose3dStride2, EqualsAtenTransposedConvolution) {
  for (auto shape : {std::vector<int64_t>{2, 5, 3, 4, 6}, std::vector<int64_t>{1, 3, 1, 1, 2}}) {
    auto x = at::randn(shape, at::kDouble);
    auto w = at::randn({shape[1], 4, 3, 3, 3}, at::kDouble), b = at::randn({4}, at::kDouble);
    auto expected = at::conv_transpose3d(x, w, b, 2, 1, 1);
    EXPECT_ALLCLOSE(ConvTranspose3dStride2(x, w, b), expected, 1e-12, 1e-12);
    EXPECT_ALLCLOSE(
        ConvTranspose3dStride2(x, w), at::conv_transpose3d(x, w, {}, 2, 1, 1), 1e-12, 1e-12);
  }
}

TEST(ConvTranspose3dStride2, GradientsEqualAten) {
  auto make = [] {
    return std::vector<at::Tensor>{at::randn({1, 3, 2, 3, 4}, at::kDouble).requires_grad_(),
                                   at::randn({3, 2, 3, 3, 3}, at::kDouble).requires_grad_(),
                                   at::randn({2}, at::kDouble).requires_grad_()};
  };
  auto a = make();
  std::vector<at::Tensor> b;
  for (auto& t : a) b.push_back(t.detach().clone().requires_grad_());
  auto upstream = at::randn({1, 2, 4, 6, 8}, at::kDouble);
  (ConvTranspose3dStride2(a[0], a[1], a[2]) * upstream).sum().backward();
  (at::conv_transpose3d(b[0], b[1], b[2], 2, 1, 1) * upstream).sum().backward();
  for (size_t i = 0; i < a.size(); ++i) EXPECT_ALLCLOSE(a[i].grad(), b[i].grad(), 1e-12, 1e-12);
}

// float32: within 1e-4 of want's largest entry; bf16: its rounding (1/256 of each entry) on
// float32 sums, and 5e-3 of the largest entry.
bool WithinPrecision(const at::Tensor& got, const at::Tensor& want, at::ScalarType dtype) {
  const double scale = want.abs().max().item<double>();
  const auto bound =
      dtype == at::kBFloat16 ? want.abs() / 128 + 5e-3 * scale : at::full_like(want, 1e-4 * scale);
  return ((got.to(at::kDouble) - want).abs() - bound).max().item<double>() <= 0.0;
}

// Runs ours(x, w) and reference(x, w) (in double, on x's and w's values) under autograd:
// ours' node must be `node`, and its values and gradients within its dtype's precision.
template <typename Ours, typename Reference>
void ExpectTrainingLayer(const std::string& what,
                         const char* node,
                         Ours ours,
                         Reference reference,
                         const at::Tensor& x_in,
                         const at::Tensor& w_in) {
  const auto dtype = x_in.scalar_type();
  auto x = x_in.clone().requires_grad_(), w = w_in.clone().requires_grad_();
  auto y = ours(x, w);
  ASSERT_EQ(y.scalar_type(), dtype) << what;
  ASSERT_TRUE(y.grad_fn() && y.grad_fn()->name().find(node) != std::string::npos)
      << what << ": " << (y.grad_fn() ? y.grad_fn()->name() : "no node");
  auto xd = x.detach().to(at::kDouble).requires_grad_();
  auto wd = w.detach().to(at::kDouble).requires_grad_();
  auto expected = reference(xd, wd);
  const auto upstream = at::randn(expected.sizes()).to(dtype);
  (y.to(at::kFloat) * upstream.to(at::kFloat)).sum().backward();
  (expected * upstream.to(at::kDouble)).sum().backward();
  EXPECT_TRUE(WithinPrecision(y, expected, dtype)) << what << " y";
  EXPECT_TRUE(WithinPrecision(x.grad(), xd.grad(), dtype)) << what << " dx";
  EXPECT_TRUE(WithinPrecision(w.grad(), wd.grad(), dtype)) << what << " dw";
}

std::vector<at::ScalarType> TrainingDtypes() {
  std::vector<at::ScalarType> dtypes{at::kFloat};
  if (DirectConv3dTakesBf16()) dtypes.push_back(at::kBFloat16);
  return dtypes;
}

// Under autograd on the CPU the U-Net's transposed convolutions (conv11's, conv9's and conv7's
// channels) run as the transpose of a stride-2 convolution (Stride2DeconvFunction): the parity
// pairs forward, oneDNN's stride-2 convolution of g for the input gradient and its weight
// gradient (the direct kernel's for 8 float32 channels). Against ATen in double, in float32 and,
// where the CPU computes bf16, in bf16.
TEST(ConvTranspose3dStride2, TrainingGradientsAreTheStride2ConvolutionsOwn) {
  if (!at::hasMKLDNN() || SelectedConv3dKernel() == Conv3dKernel::kAten) {
    GTEST_SKIP() << "no oneDNN or no m3vs kernels here";
  }
  torch::AutoGradMode grad(true);
  // {Cin, Cout, D, H, W}: g (Cout, 2D, 2H) large enough for ATen to give it to oneDNN.
  const std::vector<std::array<int64_t, 5>> shapes{
      {16, 8, 32, 24, 5}, {32, 16, 24, 16, 3}, {64, 32, 16, 12, 3}};
  for (const auto dtype : TrainingDtypes()) {
    for (const auto& s : shapes) {
      ExpectTrainingLayer(
          std::string(c10::toString(dtype)) + " " + std::to_string(s[0]) + " -> " +
              std::to_string(s[1]),
          "Stride2DeconvFunction",
          [](const at::Tensor& x, const at::Tensor& w) { return ConvTranspose3dStride2(x, w); },
          [](const at::Tensor& x, const at::Tensor& w) {
            return at::conv_transpose3d(x, w, {}, 2, 1, 1);
          },
          at::randn({1, s[0], s[2], s[3], s[4]}).to(dtype),
          (at::randn({s[0], s[1], 3, 3, 3}) * 0.1).to(dtype));
    }
  }
}

// conv1 (8 -> 16, stride 2) under autograd: oneDNN's forward, the parity pairs' input gradient
// and Stride2WeightGrad's weight gradient (Stride2ConvFunction), in float32 and bf16.
TEST(Conv3d, Stride2TrainingOfFewChannelsEqualsAten) {
  if (!at::hasMKLDNN() || SelectedConv3dKernel() == Conv3dKernel::kAten) {
    GTEST_SKIP() << "no oneDNN or no m3vs kernels here";
  }
  torch::AutoGradMode grad(true);
  const std::array<int64_t, 3> pad{1, 1, 1};
  for (const auto dtype : TrainingDtypes()) {
    ExpectTrainingLayer(
        std::string(c10::toString(dtype)) + " conv1",
        "Stride2ConvFunction",
        [&](const at::Tensor& x, const at::Tensor& w) { return Conv3d(x, w, {}, 2, pad); },
        [&](const at::Tensor& x, const at::Tensor& w) { return at::conv3d(x, w, {}, 2, pad); },
        at::randn({1, 8, 8, 12, 34}).to(dtype),
        (at::randn({16, 8, 3, 3, 3}) * 0.2).to(dtype));
  }
}

TEST(ConvTranspose3dStride2, BFloat16CloseToFloat) {
  auto x = at::randn({1, 8, 4, 4, 4}), w = at::randn({8, 4, 3, 3, 3}) * 0.2;
  auto expected = at::conv_transpose3d(x, w, {}, 2, 1, 1);
  auto y = ConvTranspose3dStride2(x.to(at::kBFloat16), w);
  EXPECT_EQ(y.scalar_type(), at::kBFloat16);
  EXPECT_ALLCLOSE(y.to(at::kFloat), expected, 2e-2, 5e-2);
}

TEST(ConvTranspose3dStride2, ReluAddEqualsSumOfTheParts) {
  auto x = at::randn({2, 5, 3, 4, 6}, at::kDouble);
  auto w = at::randn({5, 4, 3, 3, 3}, at::kDouble), b = at::randn({4}, at::kDouble);
  auto skip = at::randn({2, 4, 6, 8, 12}, at::kDouble);
  auto expected = skip + at::conv_transpose3d(x, w, b, 2, 1, 1).relu();
  torch::NoGradGuard no_grad;
  auto sum = skip.clone();
  ConvTranspose3dStride2ReluAdd(x, w, b, sum);
  EXPECT_ALLCLOSE(sum, expected, 1e-12, 1e-12);
  auto wrong = at::zeros({2, 4, 6, 8, 11}, at::kDouble);
  EXPECT_THROW(ConvTranspose3dStride2ReluAdd(x, w, b, wrong), InvalidArgument);
}

TEST(Conv3dDepthSlab, EqualsAtenWithoutDepthPadding) {
  auto x = at::randn({1, 8, 6, 10, 12}), w = at::randn({1, 8, 3, 3, 3}), b = at::randn({1});
  auto expected = at::conv3d(x, w, b, 1, at::IntArrayRef{0, 1, 1});
  EXPECT_ALLCLOSE(Conv3dDepthSlab(x, w, b), expected, 1e-5, 1e-5);  // autograd on: grouped
  torch::NoGradGuard no_grad;
  auto y = Conv3dDepthSlab(x.narrow(2, 1, 5), w, {});  // non-contiguous, no bias
  EXPECT_ALLCLOSE(y, at::conv3d(x.narrow(2, 1, 5), w, {}, 1, at::IntArrayRef{0, 1, 1}), 1e-5, 1e-5);
  EXPECT_EQ(y.sizes(), (at::IntArrayRef{1, 1, 3, 10, 12}));
}

// fp32, a batch of 1 and few values: the shapes ATen would send to slow_conv3d. Under autograd
// Conv3d runs them as two channel groups (even Cin) or through at::conv3d (odd Cin), without it
// through oneDNN directly; values and every gradient must equal the float64 convolution's.
TEST(Conv3d, EqualsAtenInValuesAndGradients) {
  for (int64_t cin : {16, 3}) {
    for (int64_t stride : {1, 2}) {
      auto x = at::randn({1, cin, 6, 5, 7}).requires_grad_();
      auto w = (at::randn({4, cin, 3, 3, 3}) * 0.2).requires_grad_();
      auto b = at::randn({4}).requires_grad_();
      auto x64 = x.detach().to(at::kDouble).requires_grad_();
      auto w64 = w.detach().to(at::kDouble).requires_grad_();
      auto b64 = b.detach().to(at::kDouble).requires_grad_();
      const std::array<int64_t, 3> pad{1, 0, 1};
      auto y = Conv3d(x, w, b, stride, pad);
      auto expected = at::conv3d(x64, w64, b64, stride, pad);
      ASSERT_EQ(y.sizes(), expected.sizes());
      EXPECT_ALLCLOSE(y.to(at::kDouble), expected, 1e-4, 1e-4);
      auto upstream = at::randn(expected.sizes(), at::kDouble);
      (y * upstream.to(at::kFloat)).sum().backward();
      (expected * upstream).sum().backward();
      EXPECT_ALLCLOSE(x.grad().to(at::kDouble), x64.grad(), 1e-4, 1e-4) << "cin " << cin;
      EXPECT_ALLCLOSE(w.grad().to(at::kDouble), w64.grad(), 1e-4, 1e-4) << "cin " << cin;
      EXPECT_ALLCLOSE(b.grad().to(at::kDouble), b64.grad(), 1e-4, 1e-4) << "cin " << cin;
      torch::NoGradGuard no_grad;
      EXPECT_ALLCLOSE(Conv3d(x.detach(), w.detach(), {}, stride, pad).to(at::kDouble),
                      at::conv3d(x64, w64, {}, stride, pad),
                      1e-4,
                      1e-4);
    }
  }
  EXPECT_THROW(Conv3d(at::zeros({1, 4, 3, 3, 3}), at::zeros({2, 3, 3, 3, 3}), {}, 1, {1, 1, 1}),
               InvalidArgument);
}

// conv0's shape (32 -> 8) runs in depth pairs: values and gradients against ATen in double,
// with the whole volume's padding (training) and a depth slab's (inference), and in bf16.
TEST(Conv3d, DepthPairsEqualAtenInValuesAndGradients) {
  using m3vs::testing::ScopedEnv;
  for (const std::array<int64_t, 3> pad : {std::array<int64_t, 3>{1, 1, 1}, {0, 1, 1}}) {
    auto x = at::randn({1, 32, 6, 5, 19}).requires_grad_();
    auto w = (at::randn({8, 32, 3, 3, 3}) * 0.1).requires_grad_();
    auto b = at::randn({8}).requires_grad_();
    {
      ScopedEnv env("M3VS_CONV3D", "aten");
      EXPECT_FALSE(Conv3dUsesDepthPairs(x, w, 1, pad));
    }
    if (!Conv3dUsesDepthPairs(x, w, 1, pad)) GTEST_SKIP() << "no oneDNN or no m3vs kernels here";
    EXPECT_FALSE(Conv3dUsesDepthPairs(x.narrow(2, 0, 5), w, 1, pad));  // an odd output depth
    EXPECT_FALSE(Conv3dUsesDepthPairs(x, w.narrow(0, 0, 4), 1, pad));
    auto x64 = x.detach().to(at::kDouble).requires_grad_();
    auto w64 = w.detach().to(at::kDouble).requires_grad_();
    auto b64 = b.detach().to(at::kDouble).requires_grad_();
    auto y = Conv3d(x, w, b, 1, pad);
    auto expected = at::conv3d(x64, w64, b64, 1, pad);
    ASSERT_EQ(y.sizes(), expected.sizes());
    EXPECT_ALLCLOSE(y.to(at::kDouble), expected, 1e-4, 1e-4);
    auto upstream = at::randn(expected.sizes(), at::kDouble);
    (y * upstream.to(at::kFloat)).sum().backward();
    (expected * upstream).sum().backward();
    EXPECT_ALLCLOSE(x.grad().to(at::kDouble), x64.grad(), 1e-4, 1e-4);
    EXPECT_ALLCLOSE(w.grad().to(at::kDouble), w64.grad(), 1e-3, 1e-4);
    EXPECT_ALLCLOSE(b.grad().to(at::kDouble), b64.grad(), 1e-3, 1e-4);
    torch::NoGradGuard no_grad;
    EXPECT_ALLCLOSE(Conv3d(x.detach(), w.detach(), b.detach(), 1, pad).to(at::kDouble),
                    expected.detach(),
                    1e-4,
                    1e-4);
    const auto y16 = Conv3d(x.detach().to(at::kBFloat16),
                            w.detach().to(at::kBFloat16),
                            b.detach().to(at::kBFloat16),
                            1,
                            pad);
    EXPECT_ALLCLOSE(y16.to(at::kDouble), expected.detach(), 0.1, 0.05);
  }
}

// In eval mode without autograd the BatchNorm is folded into the convolution; the result must
// equal the eval-mode module run with autograd on (unfolded).
TEST(ConvBnReLU2d, FoldedInferenceEqualsUnfolded) {
  for (bool relu : {true, false}) {
    ConvBnReLU2d conv(3, 5, 5, 2, 2, relu);
    RandomizeBatchNorm(conv->bn);
    conv->eval();
    auto x = at::randn({4, 3, 9, 10});
    auto unfolded = conv->forward(x, 2).detach();
    EXPECT_EQ(relu, unfolded.min().item<float>() >= 0.0f);
    torch::NoGradGuard no_grad;
    EXPECT_ALLCLOSE(conv->forward(x, 2), unfolded, 1e-5, 1e-5);
    EXPECT_ALLCLOSE(conv->forward(x.to(at::kBFloat16), 2).to(at::kFloat), unfolded, 3e-2, 6e-2);
  }
}

// Training with views > 1 against the definition: bn called on each view's group in turn, its
// outputs concatenated (values, the input and parameter gradients, the running statistics
// after two steps, num_batches_tracked), for groups of 1 and 2 images.
TEST(ConvBnReLU2d, PerViewBatchNormEqualsOneCallPerView) {
  for (int64_t group : {1, 2}) {
    SCOPED_TRACE(group);
    at::manual_seed(5);
    ConvBnReLU2d conv(3, 6, 3, 1, 1);
    RandomizeBatchNorm(conv->bn);
    ConvBnReLU2d ref(3, 6, 3, 1, 1);
    {
      torch::NoGradGuard no_grad;
      for (auto [a, b] : {std::pair{ref->conv->weight, conv->conv->weight},
                          std::pair{ref->bn->weight, conv->bn->weight},
                          std::pair{ref->bn->bias, conv->bn->bias},
                          std::pair{ref->bn->running_mean, conv->bn->running_mean},
                          std::pair{ref->bn->running_var, conv->bn->running_var}}) {
        a.copy_(b);
      }
    }
    conv->train();
    ref->train();
    const int64_t views = 3;
    for (int step = 0; step < 2; ++step) {
      // Views of different statistics, so one shared normalisation would differ.
      auto x = (at::randn({views * group, 3, 7, 8}) *
                at::arange(1, views + 1).repeat_interleave(group).view({-1, 1, 1, 1}))
                   .requires_grad_();
      auto xr = x.detach().clone().requires_grad_();
      const auto y = conv->forward(x, views);
      const auto yc = ref->conv(xr);
      std::vector<at::Tensor> parts;
      for (int64_t v = 0; v < views; ++v) parts.push_back(ref->bn(yc.narrow(0, v * group, group)));
      const auto expected = at::cat(parts).relu();
      EXPECT_ALLCLOSE(y, expected, 1e-5, 1e-5);
      const auto up = at::randn(y.sizes());
      (y * up).sum().backward();
      (expected * up).sum().backward();
      EXPECT_ALLCLOSE(x.grad(), xr.grad(), 1e-4, 1e-5);
      EXPECT_ALLCLOSE(conv->conv->weight.grad(), ref->conv->weight.grad(), 1e-4, 1e-4);
      EXPECT_ALLCLOSE(conv->bn->weight.grad(), ref->bn->weight.grad(), 1e-4, 1e-4);
      EXPECT_ALLCLOSE(conv->bn->bias.grad(), ref->bn->bias.grad(), 1e-4, 1e-4);
      EXPECT_ALLCLOSE(conv->bn->running_mean, ref->bn->running_mean, 1e-6, 1e-6);
      EXPECT_ALLCLOSE(conv->bn->running_var, ref->bn->running_var, 1e-6, 1e-6);
      EXPECT_EQ(conv->bn->num_batches_tracked.item<int64_t>(),
                ref->bn->num_batches_tracked.item<int64_t>());
    }
    EXPECT_EQ(conv->bn->num_batches_tracked.item<int64_t>(), 2 * views);
  }
}

TEST(ConvBnReLU3d, FoldedInferenceEqualsUnfolded) {
  ConvBnReLU3d conv(4, 6, 2);
  RandomizeBatchNorm(conv->bn);
  conv->eval();
  auto x = at::randn({1, 4, 8, 8, 8});
  auto unfolded = conv->forward(x).detach();
  torch::NoGradGuard no_grad;
  EXPECT_ALLCLOSE(conv->forward(x), unfolded, 1e-5, 1e-5);
}

TEST(DeconvBnReLU3d, FoldedInferenceEqualsUnfoldedAndAten) {
  DeconvBnReLU3d deconv(6, 3);
  RandomizeBatchNorm(deconv->bn);
  deconv->eval();
  auto x = at::randn({1, 6, 3, 4, 5});
  auto unfolded = deconv->forward(x).detach();
  auto aten = deconv->bn(at::conv_transpose3d(x, deconv->deconv->weight, {}, 2, 1, 1)).relu();
  EXPECT_ALLCLOSE(unfolded, aten.detach(), 1e-5, 1e-5);
  torch::NoGradGuard no_grad;
  EXPECT_ALLCLOSE(deconv->forward(x), unfolded, 1e-5, 1e-5);
  // bf16 inference runs natively (ATen's CPU bf16 transposed conv rejects these weights).
  EXPECT_ALLCLOSE(deconv->forward(x.to(at::kBFloat16)).to(at::kFloat), unfolded, 3e-2, 6e-2);
  auto skip = at::randn({1, 3, 6, 8, 10});
  auto sum = skip.clone();
  deconv->ForwardAddInPlace(x, sum);
  EXPECT_ALLCLOSE(sum, skip + unfolded, 1e-5, 1e-5);
}

}  // namespace
}  // namespace m3vs::model
