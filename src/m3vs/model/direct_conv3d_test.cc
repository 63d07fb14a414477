#include "m3vs/model/direct_conv3d.h"

#include <ATen/ATen.h>
#include <torch/csrc/autograd/grad_mode.h>

#include <string>
#include <utility>
#include <vector>

#include "m3vs/model/cost_regularization.h"
#include "m3vs/model/direct_conv3d_grad.h"
#include "m3vs/model/layers.h"
#include "m3vs/util/errors.h"

#include "tests/testing.h"

namespace m3vs::model {
namespace {

using m3vs::testing::ScopedEnv;

// The SIMD kernels this CPU runs (each test covers both where it can).
std::vector<const char*> HostKernels() {
  std::vector<const char*> kernels;
  for (const char* name : {"avx512", "avx2"}) {
    ScopedEnv env("M3VS_CONV3D", name);
    if (ToString(SelectedConv3dKernel()) == name) kernels.push_back(name);
  }
  return kernels;
}

// ATen's answer: zero padding `pad` before and `after` past the end of each axis, then a valid
// correlation, in double.
at::Tensor Reference(const at::Tensor& x,
                     const at::Tensor& w,
                     const at::Tensor& b,
                     std::array<int64_t, 3> pad,
                     std::array<int64_t, 3> after,
                     bool relu) {
  auto padded = at::constant_pad_nd(x.to(at::kDouble),
                                    {pad[2], after[2], pad[1], after[1], pad[0], after[0]});
  auto y = at::conv3d(padded, w.to(at::kDouble), b.defined() ? b.to(at::kDouble) : b);
  return relu ? y.relu() : y;
}

struct Case {
  std::vector<int64_t> x;       // (B, Cin, D, H, W)
  std::vector<int64_t> kernel;  // (Cout, kD, kH, kW)
  std::array<int64_t, 3> pad;
  bool bias, relu;
};

TEST(DirectConv3d, EqualsAtenOnTheUNetShapesAndOddOnes) {
  const auto kernels = HostKernels();
  if (kernels.empty()) GTEST_SKIP() << "no AVX2/AVX-512 kernel on this CPU";
  const std::vector<Case> cases = {
      {{1, 32, 4, 8, 40}, {8, 3, 3, 3}, {1, 1, 1}, true, true},    // conv0; W = 2.5 vectors
      {{1, 32, 3, 5, 64}, {8, 3, 3, 3}, {1, 1, 1}, false, false},  // runs of 3 and 1 vectors
      {{1, 32, 3, 5, 240}, {8, 3, 3, 3}, {1, 1, 1}, true, true},   // rows past 256 KB: whole rows
      {{1, 8, 4, 6, 24}, {1, 3, 3, 3}, {1, 1, 1}, true, false},    // prob
      {{1, 8, 2, 3, 149}, {1, 3, 3, 3}, {1, 1, 1}, true, false},   // prob, runs + pairs + 1
      {{2, 3, 3, 4, 17}, {13, 2, 3, 1}, {0, 1, 0}, true, true},    // blocks 8 + 4 + 1, B = 2
      {{1, 5, 1, 1, 1}, {7, 3, 3, 3}, {1, 1, 1}, true, false},     // one voxel: 4 + 2 + 1
      {{1, 4, 3, 3, 9}, {6, 1, 2, 3}, {2, 0, 2}, false, true},     // padding 2, 4 + 2
  };
  torch::NoGradGuard no_grad;
  for (const char* kernel : kernels) {
    ScopedEnv env("M3VS_CONV3D", kernel);
    for (const auto& c : cases) {
      auto x = at::randn(c.x);
      auto w = at::randn({c.kernel[0], c.x[1], c.kernel[1], c.kernel[2], c.kernel[3]});
      auto b = c.bias ? at::randn({c.kernel[0]}) : at::Tensor();
      DirectConv3dOptions o;
      o.padding = c.pad;
      o.relu = c.relu;
      ASSERT_TRUE(DirectConv3dApplies(x, w, o)) << kernel << " " << x.sizes();
      auto y = DirectConv3d(x, w, b, o);
      EXPECT_TRUE(y.is_contiguous());
      EXPECT_ALLCLOSE(y.to(at::kDouble), Reference(x, w, b, c.pad, c.pad, c.relu), 1e-4, 1e-4)
          << kernel << " x " << x.sizes() << " w " << w.sizes();
    }
  }
}

// bf16: the kernel multiplies the bf16 values of x and of the weight (rounded), sums in float32
// and rounds y once. Against the double reference on those rounded values, each output is off
// by at most half a bf16 step (at most 2^-8 relative) plus float32 rounding of the sums.
TEST(DirectConv3d, Bf16EqualsTheDoubleReferenceOnTheRoundedValues) {
  if (!DirectConv3dTakesBf16()) GTEST_SKIP() << "no AVX512-BF16 kernel on this CPU";
  const std::vector<Case> cases = {
      {{1, 32, 4, 8, 40}, {8, 3, 3, 3}, {1, 1, 1}, true, true},    // conv0; W = 2.5 vectors
      {{1, 32, 3, 5, 64}, {8, 3, 3, 3}, {1, 1, 1}, false, false},  // runs of 3 and 1 vectors
      {{1, 32, 3, 5, 240}, {8, 3, 3, 3}, {1, 1, 1}, true, true},   // whole rows (> 256 KB)
      {{1, 8, 2, 3, 149}, {1, 3, 3, 3}, {1, 1, 1}, true, false},   // prob, runs + pairs + 1
      {{2, 4, 3, 4, 17}, {13, 2, 3, 1}, {0, 1, 0}, true, true},    // blocks 8 + 4 + 1, B = 2
      {{1, 16, 3, 4, 20}, {8, 2, 1, 2}, {0, 0, 0}, true, false},   // a parity (2 taps)
      {{1, 2, 1, 1, 1}, {7, 3, 3, 3}, {1, 1, 1}, true, false},     // one voxel: 4 + 2 + 1
      {{1, 6, 3, 3, 9}, {6, 1, 2, 3}, {2, 0, 2}, false, true},     // padding 2, 4 + 2
      {{1, 6, 3, 4, 5}, {3, 1, 1, 1}, {0, 0, 0}, true, false},     // one tap, blocks 2 + 1
  };
  torch::NoGradGuard no_grad;
  for (const auto& c : cases) {
    const auto x = at::randn(c.x).to(at::kBFloat16);
    const auto w = at::randn({c.kernel[0], c.x[1], c.kernel[1], c.kernel[2], c.kernel[3]});
    const auto b = c.bias ? at::randn({c.kernel[0]}) : at::Tensor();
    DirectConv3dOptions o;
    o.padding = c.pad;
    o.relu = c.relu;
    for (const auto& weight : {w, w.to(at::kBFloat16)}) {
      ASSERT_TRUE(DirectConv3dApplies(x, weight, o)) << x.sizes();
      const auto y = DirectConv3d(x, weight, b, o);
      ASSERT_EQ(y.scalar_type(), at::kBFloat16);
      const auto ref = Reference(x, w.to(at::kBFloat16), b, c.pad, c.pad, c.relu);
      const auto scale = Reference(x.abs(), w.to(at::kBFloat16).abs(), {}, c.pad, c.pad, false);
      const auto err = (y.to(at::kDouble) - ref).abs() - (ref.abs() / 256 + 2e-5 * scale);
      EXPECT_LE(err.max().item<double>(), 0.0) << "x " << x.sizes() << " w " << w.sizes();
    }
  }
  // Declined: odd Cin, and bf16 forced off (M3VS_CPU_BF16=0, as for a CPU without it).
  auto x = at::randn({1, 3, 3, 3, 8}).to(at::kBFloat16);
  EXPECT_FALSE(DirectConv3dApplies(x, at::randn({8, 3, 3, 3, 3}), {}));
  ScopedEnv off("M3VS_CPU_BF16", "0");
  EXPECT_FALSE(DirectConv3dTakesBf16());
  EXPECT_FALSE(DirectConv3dApplies(
      at::randn({1, 4, 3, 3, 8}).to(at::kBFloat16), at::randn({8, 4, 3, 3, 3}), {}));
}

// The feature nets' 3x3 layers in inference: the direct kernel on one-plane views (16-row
// tiles), against ATen's conv2d in double; a 5x5 stride-2 layer goes to ATen as it is.
TEST(Conv2dInference, EqualsAtenOnTheFeatureNetLayers) {
  const auto kernels = HostKernels();
  if (kernels.empty()) GTEST_SKIP() << "no AVX2/AVX-512 kernel on this CPU";
  struct Layer {
    int64_t cin, cout, k, stride, pad, h, w;
    bool relu;
  };
  const std::vector<Layer> layers = {
      {3, 8, 3, 1, 1, 37, 50, true},    // conv0 (odd sizes: 3 tiles of 16 rows, a ragged row)
      {8, 8, 3, 1, 1, 16, 48, true},    // conv1
      {16, 16, 3, 1, 1, 20, 24, true},  // conv3
      {32, 32, 3, 1, 1, 8, 20, false},  // the release's last layer (bias, no ReLU)
      {8, 16, 5, 2, 2, 16, 20, true},   // conv2: oneDNN
  };
  torch::NoGradGuard no_grad;
  for (const char* kernel : kernels) {
    ScopedEnv env("M3VS_CONV3D", kernel);
    for (const auto& l : layers) {
      const auto x = at::randn({3, l.cin, l.h, l.w});
      const auto w = at::randn({l.cout, l.cin, l.k, l.k}) * 0.2, b = at::randn({l.cout});
      auto expected =
          at::conv2d(x.to(at::kDouble), w.to(at::kDouble), b.to(at::kDouble), l.stride, l.pad);
      if (l.relu) expected = expected.relu();
      EXPECT_ALLCLOSE(
          Conv2dInference(x, w, b, l.stride, l.pad, l.relu).to(at::kDouble), expected, 1e-4, 1e-4)
          << kernel << " " << l.cin << " -> " << l.cout << " k" << l.k;
    }
  }
}

// The same layers under autograd (ConvBnReLU2d's training convolution): values and the x and
// weight gradients against ATen in double; 8 -> 8 takes the direct kernel's autograd node,
// 32 -> 32 and the 5x5 stride-2 layer stay with ATen.
TEST(Conv2dTraining, ValuesAndGradientsEqualAten) {
  const auto kernels = HostKernels();
  if (kernels.empty()) GTEST_SKIP() << "no AVX2/AVX-512 kernel on this CPU";
  struct Layer {
    int64_t cin, cout, k, stride, pad;
    const char* node;
  };
  const std::vector<Layer> layers = {{3, 8, 3, 1, 1, "DirectConv3dFunction"},
                                     {8, 8, 3, 1, 1, "DirectConv3dFunction"},
                                     {32, 32, 3, 1, 1, "Convolution"},
                                     {8, 16, 5, 2, 2, "Convolution"}};
  torch::AutoGradMode grad(true);
  for (const char* kernel : kernels) {
    ScopedEnv env("M3VS_CONV3D", kernel);
    for (const auto& l : layers) {
      const auto x0 = at::randn({3, l.cin, 19, 36}),
                 w0 = at::randn({l.cout, l.cin, l.k, l.k}) * 0.2;
      auto x = x0.clone().requires_grad_(), w = w0.clone().requires_grad_();
      auto xd = x0.to(at::kDouble).requires_grad_(), wd = w0.to(at::kDouble).requires_grad_();
      const auto y = Conv2dTraining(x, w, l.stride, l.pad);
      const auto expected = at::conv2d(xd, wd, {}, l.stride, l.pad);
      const auto inner = y.grad_fn()->name().find("Squeeze") != std::string::npos
                             ? y.grad_fn()->next_edges().at(0).function
                             : y.grad_fn();
      EXPECT_NE(inner->name().find(l.node), std::string::npos) << inner->name();
      EXPECT_ALLCLOSE(y.to(at::kDouble), expected, 1e-4, 1e-4) << kernel << " " << l.cin;
      const auto upstream = at::randn(expected.sizes(), at::kDouble);
      (y * upstream.to(at::kFloat)).sum().backward();
      (expected * upstream).sum().backward();
      EXPECT_ALLCLOSE(x.grad().to(at::kDouble), xd.grad(), 1e-3, 1e-4) << kernel << " dx";
      EXPECT_ALLCLOSE(w.grad().to(at::kDouble), wd.grad(), 1e-3, 1e-4) << kernel << " dw";
    }
  }
}

TEST(DirectConv3d, ReadsADepthSlabOfALargerBufferInPlace) {
  const auto kernels = HostKernels();
  if (kernels.empty()) GTEST_SKIP() << "no AVX2/AVX-512 kernel on this CPU";
  torch::NoGradGuard no_grad;
  auto buffer = at::randn({1, 32, 9, 8, 48});
  auto x = buffer.narrow(2, 2, 5);  // not contiguous: planes [2, 7) of 9
  ASSERT_FALSE(x.is_contiguous());
  auto w = at::randn({8, 32, 3, 3, 3}), b = at::randn({8});
  DirectConv3dOptions o;
  o.padding = {0, 1, 1};  // the slab carries its own halo planes
  for (const char* kernel : kernels) {
    ScopedEnv env("M3VS_CONV3D", kernel);
    EXPECT_ALLCLOSE(DirectConv3d(x, w, b, o).to(at::kDouble),
                    Reference(x, w, b, {0, 1, 1}, {0, 1, 1}, false),
                    1e-4,
                    1e-4)
        << kernel;
  }
}

TEST(DirectConv3d, ExplicitOutputSizeReadsZerosPastTheEnd) {
  // The transposed convolution's odd parity: taps x[m] and x[m + 1], zero past the end.
  const auto kernels = HostKernels();
  if (kernels.empty()) GTEST_SKIP() << "no AVX2/AVX-512 kernel on this CPU";
  torch::NoGradGuard no_grad;
  auto x = at::randn({1, 16, 3, 4, 20});
  auto w = at::randn({8, 16, 2, 1, 2}), b = at::randn({8});
  DirectConv3dOptions o;
  o.padding = {0, 0, 0};
  o.out_size = {3, 4, 20};
  for (const char* kernel : kernels) {
    ScopedEnv env("M3VS_CONV3D", kernel);
    EXPECT_ALLCLOSE(DirectConv3d(x, w, b, o).to(at::kDouble),
                    Reference(x, w, b, {0, 0, 0}, {1, 0, 1}, false),
                    1e-4,
                    1e-4)
        << kernel;
  }
}

TEST(DirectConv3d, DeclinesWhatItDoesNotCompute) {
  auto x = at::randn({1, 4, 3, 3, 8});
  auto w = at::randn({8, 4, 3, 3, 3});
  DirectConv3dOptions o;
  {
    ScopedEnv env("M3VS_CONV3D", "aten");
    torch::NoGradGuard no_grad;
    EXPECT_FALSE(DirectConv3dApplies(x, w, o));
    EXPECT_THROW(DirectConv3d(x, w, {}, o), InvalidArgument);
  }
  if (HostKernels().empty()) return;
  torch::NoGradGuard no_grad;
  EXPECT_TRUE(DirectConv3dApplies(x, w, o));
  EXPECT_FALSE(DirectConv3dApplies(x.to(at::kDouble), w.to(at::kDouble), o));
  EXPECT_FALSE(DirectConv3dApplies(x, at::randn({17, 4, 3, 3, 3}), o));  // Cout > 16
  EXPECT_FALSE(DirectConv3dApplies(x, at::randn({8, 4, 5, 3, 3}), o));   // 5 taps
  EXPECT_FALSE(DirectConv3dApplies(x, at::randn({8, 3, 3, 3, 3}), o));   // Cin mismatch
  EXPECT_FALSE(DirectConv3dApplies(x.transpose(3, 4), w, o));            // W not contiguous
  {
    torch::AutoGradMode grad(true);
    EXPECT_FALSE(DirectConv3dApplies(x, w, o));  // values only: autograd goes to ATen
  }
  DirectConv3dOptions bad = o;
  bad.padding = {0, 3, 0};
  EXPECT_THROW(bad.Check(), InvalidArgument);
  EXPECT_THROW(DirectConv3d(x, w, {}, bad), InvalidArgument);
  EXPECT_EQ(o.ToString(), "padding=(1,1,1) out_size=auto relu=0 max_out_channels=16");
}

TEST(DirectConv3d, UNetInferenceMatchesTheAtenPath) {
  // The whole CostRegNet in eval mode: conv0, prob and conv11's parities through the kernel,
  // the rest through oneDNN, against every layer through oneDNN.
  if (HostKernels().empty()) GTEST_SKIP() << "no AVX2/AVX-512 kernel on this CPU";
  CostRegNet net;
  net->eval();
  torch::NoGradGuard no_grad;
  auto volume = at::randn({1, 32, 16, 16, 24});
  at::Tensor aten;
  {
    ScopedEnv env("M3VS_CONV3D", "aten");
    aten = net->forward(volume.clone());
  }
  EXPECT_ALLCLOSE(net->forward(volume.clone()), aten, 1e-4, 1e-4);
}

// Training: values and the x, weight and bias gradients of DirectConv3dWithGrad against ATen's
// autograd in double, on every kernel this CPU runs: the U-Net's shapes (prob, conv11's parities
// with their zeros past the end), odd widths, blocks of 8 + 4 + 1, B = 2, padding 0 and 2.
TEST(DirectConv3dWithGrad, ValuesAndGradientsEqualAten) {
  const auto kernels = HostKernels();
  if (kernels.empty()) GTEST_SKIP() << "no AVX2/AVX-512 kernel on this CPU";
  struct GradCase {
    std::vector<int64_t> x, kernel;
    std::array<int64_t, 3> pad, after;  // after: zeros past the end (out_size - natural)
  };
  const std::vector<GradCase> cases = {
      {{1, 8, 4, 6, 40}, {1, 3, 3, 3}, {1, 1, 1}, {1, 1, 1}},   // prob
      {{1, 16, 3, 4, 19}, {8, 2, 1, 2}, {0, 0, 0}, {1, 0, 1}},  // a conv11 parity
      {{2, 3, 3, 5, 17}, {13, 3, 3, 3}, {1, 1, 1}, {1, 1, 1}},  // 8 + 4 + 1, B = 2
      {{1, 4, 3, 3, 9}, {3, 1, 2, 3}, {0, 1, 2}, {0, 1, 2}},    // front padding 0
  };
  for (const char* kernel : kernels) {
    ScopedEnv env("M3VS_CONV3D", kernel);
    for (const auto& c : cases) {
      auto x = at::randn(c.x).requires_grad_();
      auto w = (at::randn({c.kernel[0], c.x[1], c.kernel[1], c.kernel[2], c.kernel[3]}) * 0.2)
                   .requires_grad_();
      auto b = at::randn({c.kernel[0]}).requires_grad_();
      DirectConv3dOptions o;
      o.padding = c.pad;
      for (int axis = 0; axis < 3; ++axis) {
        o.out_size[axis] = c.x[2 + axis] + c.pad[axis] + c.after[axis] - c.kernel[1 + axis] + 1;
      }
      ASSERT_TRUE(DirectConv3dGradApplies(x, w, o)) << o.ToString();
      auto y = DirectConv3dWithGrad(x, w, b, o);
      auto x64 = x.detach().to(at::kDouble).requires_grad_();
      auto w64 = w.detach().to(at::kDouble).requires_grad_();
      auto b64 = b.detach().to(at::kDouble).requires_grad_();
      auto expected = Reference(x64, w64, b64, c.pad, c.after, false);
      ASSERT_EQ(y.sizes(), expected.sizes()) << kernel;
      EXPECT_ALLCLOSE(y.to(at::kDouble), expected, 1e-4, 1e-4);
      auto upstream = at::randn(expected.sizes(), at::kDouble);
      (y * upstream.to(at::kFloat)).sum().backward();
      (expected * upstream).sum().backward();
      EXPECT_ALLCLOSE(x.grad().to(at::kDouble), x64.grad(), 1e-4, 1e-4) << kernel;
      EXPECT_ALLCLOSE(w.grad().to(at::kDouble), w64.grad(), 1e-3, 1e-4) << kernel;
      EXPECT_ALLCLOSE(b.grad().to(at::kDouble), b64.grad(), 1e-3, 1e-4) << kernel;
    }
  }
  // A fused ReLU, or an input gradient the kernel cannot compute (front padding 3), is declined.
  DirectConv3dOptions relu;
  relu.relu = true;
  EXPECT_FALSE(
      DirectConv3dGradApplies(at::zeros({1, 2, 3, 3, 3}), at::zeros({1, 2, 3, 3, 3}), relu));
  DirectConv3dOptions wide;
  wide.padding = {0, 0, 0};
  EXPECT_FALSE(
      DirectConv3dGradApplies(at::zeros({1, 2, 3, 3, 5}), at::zeros({1, 2, 1, 1, 5}), wide));
}

TEST(DirectConv3dWeightGrad, StrideTwoAlongDepthAndHeightEqualsAten) {
  const auto kernels = HostKernels();
  if (kernels.empty()) GTEST_SKIP() << "no AVX2/AVX-512 kernel on this CPU";
  for (const char* kernel : kernels) {
    ScopedEnv env("M3VS_CONV3D", kernel);
    auto x = at::randn({2, 3, 6, 7, 21});
    auto g = at::randn({2, 5, 3, 4, 21});  // stride (2, 2, 1), padding 1
    auto w = at::zeros({5, 3, 3, 3, 3});
    const std::array<int64_t, 3> stride{2, 2, 1}, ones{1, 1, 1}, zeros{0, 0, 0};
    auto expected = std::get<1>(at::convolution_backward(g.to(at::kDouble),
                                                         x.to(at::kDouble),
                                                         w.to(at::kDouble),
                                                         c10::nullopt,
                                                         stride,
                                                         ones,
                                                         ones,
                                                         false,
                                                         zeros,
                                                         1,
                                                         {false, true, false}));
    EXPECT_ALLCLOSE(
        DirectConv3dWeightGrad(x, g, {3, 3, 3}, {}, 2).to(at::kDouble), expected, 1e-3, 1e-4)
        << kernel;
    EXPECT_THROW(DirectConv3dWeightGrad(x, g, {3, 3, 3}, {}, 1), InvalidArgument);  // wrong size
  }
}

// Training layers that now run the kernel under autograd, in float against ATen in double: a
// stride-2 convolution of few channels (conv1), its transpose (conv11: the parity pairs forward,
// the gradients as conv1's forward and weight gradient), conv0 (32 input channels: an input
// gradient of 4 blocks of 8), and prob.
TEST(DirectConv3dWithGrad, TrainingLayersEqualAten) {
  const auto kernels = HostKernels();
  if (kernels.empty()) GTEST_SKIP() << "no AVX2/AVX-512 kernel on this CPU";
  auto check = [](const char* what,
                  const char* node,
                  auto&& ours,
                  auto&& reference,
                  std::vector<at::Tensor> in) {
    std::vector<at::Tensor> a, b;
    for (auto& t : in) {
      a.push_back(t.clone().requires_grad_());
      b.push_back(t.to(at::kDouble).requires_grad_());
    }
    auto y = ours(a), expected = reference(b);
    ASSERT_EQ(y.sizes(), expected.sizes()) << what;
    ASSERT_NE(y.grad_fn()->name().find(node), std::string::npos) << y.grad_fn()->name();
    EXPECT_ALLCLOSE(y.to(at::kDouble), expected, 1e-4, 1e-4) << what;
    auto upstream = at::randn(expected.sizes(), at::kDouble);
    (y * upstream.to(at::kFloat)).sum().backward();
    (expected * upstream).sum().backward();
    for (size_t i = 0; i < a.size(); ++i) {
      EXPECT_ALLCLOSE(a[i].grad().to(at::kDouble), b[i].grad(), 1e-3, 1e-4) << what << " " << i;
    }
  };
  const std::array<int64_t, 3> pad{1, 1, 1};
  for (const char* kernel : kernels) {
    ScopedEnv env("M3VS_CONV3D", kernel);
    check(
        "conv1",
        "Stride2ConvFunction",
        [&](auto& t) { return Conv3d(t[0], t[1], {}, 2, pad); },
        [&](auto& t) { return at::conv3d(t[0], t[1], {}, 2, pad); },
        {at::randn({1, 8, 4, 6, 34}), at::randn({16, 8, 3, 3, 3}) * 0.2});
    check(
        "conv11",
        "Stride2DeconvFunction",
        [&](auto& t) { return ConvTranspose3dStride2(t[0], t[1]); },
        [&](auto& t) { return at::conv_transpose3d(t[0], t[1], {}, 2, 1, 1); },
        {at::randn({1, 16, 3, 4, 9}), at::randn({16, 8, 3, 3, 3}) * 0.2});
    check(
        "conv0",
        "DirectConv3dFunction",
        [&](auto& t) { return Conv3d(t[0], t[1], {}, 1, pad); },
        [&](auto& t) { return at::conv3d(t[0], t[1], {}, 1, pad); },
        {at::randn({1, 32, 4, 6, 36}), at::randn({8, 32, 3, 3, 3}) * 0.1});
    check(
        "prob",
        "DirectConv3dFunction",
        [&](auto& t) { return Conv3d(t[0], t[1], t[2], 1, pad); },
        [&](auto& t) { return at::conv3d(t[0], t[1], t[2], 1, pad); },
        {at::randn({1, 8, 4, 6, 20}), at::randn({1, 8, 3, 3, 3}) * 0.2, at::randn({1})});
  }
}

// conv0 (32 -> 8) in bf16 training where the CPU has AVX512-BF16: the forward, the input
// gradient and the weight gradient from the direct kernel's bf16 rows (DirectConv3dWithGrad);
// values, dx, dw and the bias gradient against float64 on the bf16 values.
TEST(DirectConv3dWithGrad, Bf16TrainingConv0InTheDirectKernel) {
  if (!DirectConv3dTakesBf16()) GTEST_SKIP() << "no AVX512-BF16 kernel on this CPU";
  torch::AutoGradMode grad(true);
  auto xb = at::randn({1, 32, 6, 5, 20}).to(at::kBFloat16).requires_grad_();
  auto w = (at::randn({8, 32, 3, 3, 3}) * 0.1).requires_grad_();
  auto b = at::randn({8}).requires_grad_();
  auto y = Conv3d(xb, w.to(at::kBFloat16), b.to(at::kBFloat16), 1, {1, 1, 1});
  ASSERT_EQ(y.scalar_type(), at::kBFloat16);
  ASSERT_TRUE(y.grad_fn() && y.grad_fn()->name().find("DirectConv3dFunction") != std::string::npos)
      << (y.grad_fn() ? y.grad_fn()->name() : "no node");
  auto xd = xb.detach().to(at::kDouble).requires_grad_();
  auto wd = w.detach().to(at::kBFloat16).to(at::kDouble).requires_grad_();
  auto bd = b.detach().to(at::kBFloat16).to(at::kDouble).requires_grad_();
  auto expected = at::conv3d(xd, wd, bd, 1, 1);
  auto close = [](const at::Tensor& got, const at::Tensor& want, double of_scale = 1e-3) {
    const double scale = want.abs().max().item<double>();
    return ((got.to(at::kDouble) - want).abs() - (want.abs() / 128 + of_scale * scale))
               .max()
               .item<double>() <= 0.0;
  };
  EXPECT_TRUE(close(y, expected));
  const auto upstream = at::randn(expected.sizes(), at::kDouble).to(at::kBFloat16);
  (y.to(at::kFloat) * upstream.to(at::kFloat)).sum().backward();
  (expected * upstream.to(at::kDouble)).sum().backward();
  EXPECT_TRUE(close(xb.grad(), xd.grad())) << "dx";
  // The direct bf16 weight gradient's products are exact and its sums float32, so dw meets the
  // same bound (oneDNN's, which rounded partial sums to bf16, needed 5e-3 of the largest entry).
  EXPECT_TRUE(close(w.grad(), wd.grad())) << "dw";
  EXPECT_TRUE(close(b.grad(), bd.grad())) << "db";
}

// Which bf16 calls the direct autograd node takes: kW = 3 with W padding 1 (its bf16 weight
// gradient) and an even Cout (its input gradient's bf16 call); the others (prob's 8 -> 1, a
// kW = 1 depth-pair call) go elsewhere, and the kW = 1 one still has oneDNN's right gradients.
TEST(DirectConv3dWithGrad, Bf16TakesOnlyWhatItsBf16GradientsCompute) {
  if (!DirectConv3dTakesBf16()) GTEST_SKIP() << "no AVX512-BF16 kernel on this CPU";
  const auto bf = at::TensorOptions().dtype(at::kBFloat16);
  DirectConv3dOptions o;
  EXPECT_TRUE(
      DirectConv3dGradApplies(at::zeros({1, 32, 4, 4, 8}, bf), at::zeros({8, 32, 3, 3, 3}, bf), o));
  EXPECT_FALSE(
      DirectConv3dGradApplies(at::zeros({1, 8, 4, 4, 8}, bf), at::zeros({1, 8, 3, 3, 3}, bf), o))
      << "odd Cout";
  EXPECT_FALSE(
      DirectConv3dGradApplies(at::zeros({1, 31, 4, 4, 8}, bf), at::zeros({8, 31, 3, 3, 3}, bf), o))
      << "odd Cin";
  DirectConv3dOptions narrow;
  narrow.padding = {1, 1, 0};
  EXPECT_FALSE(DirectConv3dGradApplies(
      at::zeros({1, 32, 4, 4, 8}, bf), at::zeros({8, 32, 3, 3, 1}, bf), narrow))
      << "kW = 1";
  EXPECT_TRUE(
      DirectConv3dGradApplies(at::zeros({1, 32, 4, 4, 8}), at::zeros({8, 32, 3, 3, 1}), narrow))
      << "float32 kW = 1";

  torch::AutoGradMode grad(true);
  auto xb = at::randn({1, 32, 6, 5, 9}).to(at::kBFloat16).requires_grad_();
  auto w = (at::randn({8, 32, 3, 3, 1}) * 0.1).to(at::kBFloat16).requires_grad_();
  auto y = Conv3d(xb, w, {}, 1, {1, 1, 0});
  ASSERT_TRUE(y.grad_fn() && y.grad_fn()->name().find("DirectConv3dFunction") == std::string::npos)
      << y.grad_fn()->name();
  auto xd = xb.detach().to(at::kDouble).requires_grad_();
  auto wd = w.detach().to(at::kDouble).requires_grad_();
  auto expected = at::conv3d(xd, wd, {}, 1, at::IntArrayRef{1, 1, 0});
  const auto upstream = at::randn(expected.sizes(), at::kDouble).to(at::kBFloat16);
  (y.to(at::kFloat) * upstream.to(at::kFloat)).sum().backward();
  (expected * upstream.to(at::kDouble)).sum().backward();
  auto close = [](const at::Tensor& got, const at::Tensor& want, double of_scale) {
    const double scale = want.abs().max().item<double>();
    return ((got.to(at::kDouble) - want).abs() - (want.abs() / 128 + of_scale * scale))
               .max()
               .item<double>() <= 0.0;
  };
  EXPECT_TRUE(close(y, expected, 1e-3));
  EXPECT_TRUE(close(xb.grad(), xd.grad(), 5e-3)) << "dx";
  EXPECT_TRUE(close(w.grad(), wd.grad(), 5e-3)) << "dw";
}

// bf16 under autograd, the layers oneDNN's bf16 backward runs as a reference loop: prob in the
// direct kernel's bf16 rows with a zero second output channel (a slice of it) where the CPU has
// AVX512-BF16, else in float32 between casts, as a conv11 too small for Stride2DeconvFunction.
// Values and gradients against float64 on the bf16 values, within bf16 rounding.
TEST(DirectConv3dWithGrad, Bf16TrainingRunsProbAndSmallConv11InTheDirectKernel) {
  if (HostKernels().empty()) GTEST_SKIP() << "no AVX2/AVX-512 kernel on this CPU";
  auto check = [](const char* what,
                  const char* outer,
                  const char* node,
                  auto&& ours,
                  auto&& reference,
                  at::Tensor x,
                  at::Tensor w) {
    auto xb = x.to(at::kBFloat16).requires_grad_(), wm = w.clone().requires_grad_();
    auto xd = xb.detach().to(at::kDouble).requires_grad_();
    auto wd = w.to(at::kBFloat16).to(at::kDouble).requires_grad_();
    auto y = ours(xb, wm.to(at::kBFloat16));  // as the model casts its float32 weights
    auto expected = reference(xd, wd);
    ASSERT_EQ(y.scalar_type(), at::kBFloat16) << what;
    ASSERT_NE(y.grad_fn()->name().find(outer), std::string::npos) << what << y.grad_fn()->name();
    const auto inner = y.grad_fn()->next_edges().at(0).function;  // under the cast or slice
    ASSERT_TRUE(inner && inner->name().find(node) != std::string::npos) << what;
    auto close = [](const at::Tensor& got, const at::Tensor& want) {
      const double scale = want.abs().max().item<double>();
      return ((got.to(at::kDouble) - want).abs() - (want.abs() / 128 + 1e-3 * scale))
                 .max()
                 .item<double>() <= 0.0;
    };
    EXPECT_TRUE(close(y, expected)) << what;
    const auto upstream = at::randn(expected.sizes(), at::kDouble).to(at::kBFloat16);
    (y.to(at::kFloat) * upstream.to(at::kFloat)).sum().backward();
    (expected * upstream.to(at::kDouble)).sum().backward();
    EXPECT_TRUE(close(xb.grad(), xd.grad())) << what << " dx";
    EXPECT_TRUE(close(wm.grad(), wd.grad())) << what << " dw";
  };
  torch::AutoGradMode grad(true);
  check(
      "prob",
      DirectConv3dTakesBf16() ? "SliceBackward" : "ToCopyBackward",
      "DirectConv3dFunction",
      [](const at::Tensor& x, const at::Tensor& w) {
        return Conv3d(x, w, {}, 1, {1, 1, 1});
      },
      [](const at::Tensor& x, const at::Tensor& w) { return at::conv3d(x, w, {}, 1, 1); },
      at::randn({1, 8, 4, 6, 20}),
      at::randn({1, 8, 3, 3, 3}) * 0.2);
  check(
      "conv11",
      "ToCopyBackward",
      "Stride2DeconvFunction",
      [](const at::Tensor& x, const at::Tensor& w) { return ConvTranspose3dStride2(x, w); },
      [](const at::Tensor& x, const at::Tensor& w) {
        return at::conv_transpose3d(x, w, {}, 2, 1, 1);
      },
      at::randn({1, 16, 3, 4, 9}),
      at::randn({16, 8, 3, 3, 3}) * 0.2);
}

TEST(DirectConv3dWithGrad, UNetTrainingGradientsMatchTheAtenPath) {
  // CostRegNet in training mode (batch statistics), forward and backward: every layer through
  // oneDNN against the direct kernel where it now applies (prob, conv1, conv11).
  if (HostKernels().empty()) GTEST_SKIP() << "no AVX2/AVX-512 kernel on this CPU";
  CostRegNet net;
  net->train();
  auto volume = at::randn({1, 32, 8, 16, 24});
  auto upstream = at::randn({1, 8, 16, 24});
  auto run = [&] {
    for (auto& p : net->parameters()) p.mutable_grad() = at::Tensor();
    auto v = volume.clone().requires_grad_();
    auto y = net->forward(v);
    (y * upstream).sum().backward();
    std::vector<at::Tensor> out{y.detach(), v.grad()};
    for (auto& p : net->parameters()) out.push_back(p.grad().clone());
    return out;
  };
  std::vector<at::Tensor> aten;
  {
    ScopedEnv env("M3VS_CONV3D", "aten");
    aten = run();
  }
  const auto ours = run();
  ASSERT_EQ(ours.size(), aten.size());
  for (size_t i = 0; i < ours.size(); ++i) {
    // Relative to each tensor's scale: BatchNorm's batch statistics amplify rounding.
    const double scale = aten[i].abs().max().item<double>() + 1e-6;
    EXPECT_LT((ours[i] - aten[i]).abs().max().item<double>() / scale, 1e-3) << "tensor " << i;
  }
}

// What StoreParityPair must leave in dst: parities (a, p, 0) = y0 and (a, p, 1) = y1 stored
// (or added) through ATen's stride-2 views of a copy.
at::Tensor ThroughTheViews(const at::Tensor& dst,
                           int64_t a,
                           int64_t p,
                           const at::Tensor& y0,
                           const at::Tensor& y1,
                           bool add) {
  auto expected = dst.clone();
  const int64_t b = y0.size(0), c = y0.size(1), d = y0.size(2), h = y0.size(3), w = y0.size(4);
  auto view = expected.view({b, c, d, 2, h, 2, w, 2}).select(5, p).select(3, a);
  for (int64_t q = 0; q < 2; ++q) {
    if (add) {
      view.select(5, q).add_(q == 0 ? y0 : y1);
    } else {
      view.select(5, q).copy_(q == 0 ? y0 : y1);
    }
  }
  return expected;
}

TEST(StoreParityPair, StoresAndAddsTheTwoWidthParitiesLikeTheStridedViews) {
  const auto kernels = HostKernels();
  if (kernels.empty()) GTEST_SKIP() << "no AVX2/AVX-512 kernel on this CPU";
  // W = 21: whole vectors of 16 (AVX-512) or 8 (AVX2) and a scalar tail; B = 2, C = 3.
  const int64_t b = 2, c = 3, d = 2, h = 3, w = 21;
  for (const char* kernel : kernels) {
    ScopedEnv env("M3VS_CONV3D", kernel);
    for (bool add : {false, true}) {
      for (int64_t a = 0; a < 2; ++a) {
        for (int64_t p = 0; p < 2; ++p) {
          auto y0 = at::randn({b, c, d, h, w}), y1 = at::randn({b, c, d, h, w});
          auto dst = at::randn({b, c, 2 * d, 2 * h, 2 * w});
          const auto expected = ThroughTheViews(dst, a, p, y0, y1, add);
          ASSERT_TRUE(StoreParityPair(dst, a, p, y0, y1, add)) << kernel;
          EXPECT_TRUE(at::equal(dst, expected))
              << kernel << " add " << add << " a " << a << " p " << p;
        }
      }
    }
    // Not applicable: nothing is touched.
    auto dst = at::zeros({1, 1, 4, 4, 4});
    EXPECT_FALSE(
        StoreParityPair(dst, 0, 0, at::ones({1, 1, 2, 2, 3}), at::ones({1, 1, 2, 2, 3}), false));
    EXPECT_FALSE(StoreParityPair(dst,
                                 0,
                                 0,
                                 at::ones({1, 1, 2, 2, 2}, at::kDouble),
                                 at::ones({1, 1, 2, 2, 2}, at::kDouble),
                                 false));
    EXPECT_FALSE(StoreParityPair(
        dst, 0, 0, at::ones({1, 1, 2, 2, 4}).narrow(4, 0, 2), at::ones({1, 1, 2, 2, 2}), false));
    EXPECT_EQ(dst.abs().sum().item<double>(), 0.0);
  }
}

// bf16 (AVX512-BF16): the stores are exact, and each add is ATen's bf16 add (the float32 sum
// rounded to bf16), bit for bit. W = 37: two vectors of 16 and a masked tail of 5.
TEST(StoreParityPair, Bf16StoresAndAddsBitForBitLikeTheStridedViews) {
  if (!DirectConv3dTakesBf16()) GTEST_SKIP() << "no AVX512-BF16 kernel on this CPU";
  const int64_t b = 1, c = 2, d = 2, h = 3, w = 37;
  for (bool add : {false, true}) {
    for (int64_t a = 0; a < 2; ++a) {
      for (int64_t p = 0; p < 2; ++p) {
        auto y0 = at::randn({b, c, d, h, w}).to(at::kBFloat16);
        auto y1 = at::randn({b, c, d, h, w}).to(at::kBFloat16);
        auto dst = at::randn({b, c, 2 * d, 2 * h, 2 * w}).to(at::kBFloat16);
        const auto expected = ThroughTheViews(dst, a, p, y0, y1, add);
        ASSERT_TRUE(StoreParityPair(dst, a, p, y0, y1, add));
        EXPECT_TRUE(at::equal(dst, expected)) << "add " << add << " a " << a << " p " << p;
      }
    }
  }
  ScopedEnv off("M3VS_CPU_BF16", "0");
  auto y = at::ones({1, 1, 2, 2, 2}, at::kBFloat16);
  EXPECT_FALSE(StoreParityPair(at::zeros({1, 1, 4, 4, 4}, at::kBFloat16), 0, 0, y, y, false));
}

// LoadParityPair: exactly the stride-2 views' contiguous copies, float32 on every kernel and bf16
// where the CPU has AVX512-BF16; W = 21 and 37: whole vectors and a scalar tail.
TEST(LoadParityPair, EqualsTheStridedViewsCopied) {
  const auto kernels = HostKernels();
  if (kernels.empty()) GTEST_SKIP() << "no AVX2/AVX-512 kernel on this CPU";
  std::vector<std::pair<const char*, at::ScalarType>> runs;
  for (const char* kernel : kernels) runs.emplace_back(kernel, at::kFloat);
  if (DirectConv3dTakesBf16()) runs.emplace_back("avx512", at::kBFloat16);
  for (const auto& [kernel, type] : runs) {
    ScopedEnv env("M3VS_CONV3D", kernel);
    for (int64_t w : {21, 37}) {
      const int64_t b = 2, c = 3, d = 2, h = 3;
      const auto src = at::randn({b, c, 2 * d, 2 * h, 2 * w}).to(type);
      const auto view = src.view({b, c, d, 2, h, 2, w, 2});
      for (int64_t a = 0; a < 2; ++a) {
        for (int64_t p = 0; p < 2; ++p) {
          auto y0 = at::zeros({b, c, d, h, w}, src.options()), y1 = at::zeros_like(y0);
          ASSERT_TRUE(LoadParityPair(src, a, p, y0, y1)) << kernel;
          EXPECT_TRUE(at::equal(y0, view.select(7, 0).select(5, p).select(3, a).contiguous()));
          EXPECT_TRUE(at::equal(y1, view.select(7, 1).select(5, p).select(3, a).contiguous()));
        }
      }
    }
  }
  auto y = at::zeros({1, 1, 2, 2, 2});
  EXPECT_FALSE(LoadParityPair(at::ones({1, 1, 4, 4, 5}), 0, 0, y, y));  // sizes
  EXPECT_FALSE(LoadParityPair(at::ones({1, 1, 4, 4, 4}), 0, 2, y, y));  // p
  EXPECT_FALSE(LoadParityPair(at::ones({1, 1, 4, 4, 4}, at::kDouble), 0, 0, y, y));
  EXPECT_EQ(y.abs().sum().item<double>(), 0.0);
}

// DirectConv3dParityPair: bit for bit DirectConv3d's two parities followed by StoreParityPair,
// on every kernel this CPU runs and in bf16 where it has AVX512-BF16: widths of whole vectors
// and masked tails, channel counts whose pairs fill blocks of 8 + 4 + 2, B = 2, with and
// without the add and the ReLU.
TEST(DirectConv3dParityPair, EqualsTwoParitiesAndTheirStoreBitForBit) {
  const auto kernels = HostKernels();
  if (kernels.empty()) GTEST_SKIP() << "no AVX2/AVX-512 kernel on this CPU";
  torch::NoGradGuard no_grad;
  std::vector<std::pair<const char*, at::ScalarType>> runs;
  for (const char* kernel : kernels) runs.emplace_back(kernel, at::kFloat);
  if (DirectConv3dTakesBf16()) runs.emplace_back("avx512", at::kBFloat16);
  int checked = 0;
  for (const auto& [kernel, type] : runs) {
    ScopedEnv env("M3VS_CONV3D", kernel);
    for (int64_t w : {5, 16, 21, 40}) {
      for (int64_t c : {1, 3, 7}) {  // pairs of 2, 6 (4 + 2), 14 (8 + 4 + 2) channels
        const bool add = (w + c) % 2 == 0, relu = c != 3;
        const int64_t b = 2, cin = 6, d = 3, h = 4;
        auto x = at::randn({b, cin, d, h, w}).to(type);
        auto bias = at::randn({c}).to(type);
        for (int64_t a = 0; a < 2; ++a) {
          for (int64_t p = 0; p < 2; ++p) {
            auto k0 = at::randn({c, cin, a + 1, p + 1, 1}).to(type);
            auto k1 = at::randn({c, cin, a + 1, p + 1, 2}).to(type);
            DirectConv3dOptions o;
            o.padding = {0, 0, 0};
            o.out_size = {d, h, w};
            o.relu = relu;
            auto expected = at::randn({b, c, 2 * d, 2 * h, 2 * w}).to(type);
            auto dst = expected.clone();
            ASSERT_TRUE(StoreParityPair(
                expected, a, p, DirectConv3d(x, k0, bias, o), DirectConv3d(x, k1, bias, o), add));
            ASSERT_TRUE(DirectConv3dParityPair(x, k0, k1, bias, relu, dst, a, p, add));
            EXPECT_TRUE(at::equal(dst, expected))
                << kernel << " " << type << " w " << w << " c " << c << " a " << a << " p " << p;
            ++checked;
          }
        }
      }
    }
  }
  EXPECT_GE(checked, 48);
}

TEST(DirectConv3dParityPair, DeclinesWhatItDoesNotComputeAndTouchesNothing) {
  if (HostKernels().empty()) GTEST_SKIP() << "no AVX2/AVX-512 kernel on this CPU";
  torch::NoGradGuard no_grad;
  const auto x = at::randn({1, 4, 2, 3, 5});
  const auto k0 = at::randn({2, 4, 1, 1, 1}), k1 = at::randn({2, 4, 1, 1, 2});
  auto dst = at::zeros({1, 2, 4, 6, 10});
  EXPECT_FALSE(DirectConv3dParityPair(x, k1, k1, {}, false, dst, 0, 0, false));  // k0 kW 2
  EXPECT_FALSE(DirectConv3dParityPair(x, k0, k0, {}, false, dst, 0, 0, false));  // k1 kW 1
  EXPECT_FALSE(DirectConv3dParityPair(x, k0, k1, at::ones({3}), false, dst, 0, 0, false));
  EXPECT_FALSE(DirectConv3dParityPair(x, k0, k1, {}, false, dst, 2, 0, false));  // a
  auto wrong = at::zeros({1, 2, 4, 6, 11});
  EXPECT_FALSE(DirectConv3dParityPair(x, k0, k1, {}, false, wrong, 0, 0, false));
  auto strided = at::zeros({1, 2, 4, 6, 20}).narrow(4, 0, 10);
  EXPECT_FALSE(DirectConv3dParityPair(x, k0, k1, {}, false, strided, 0, 0, false));
  auto as_double = at::zeros({1, 2, 4, 6, 10}, at::kDouble);
  EXPECT_FALSE(DirectConv3dParityPair(x.to(at::kDouble),
                                      k0.to(at::kDouble),
                                      k1.to(at::kDouble),
                                      {},
                                      false,
                                      as_double,
                                      0,
                                      0,
                                      false));
  {
    ScopedEnv env("M3VS_CONV3D", "aten");
    EXPECT_FALSE(DirectConv3dParityPair(x, k0, k1, {}, false, dst, 0, 0, false));
  }
  {
    c10::AutoGradMode grad(true);
    EXPECT_FALSE(DirectConv3dParityPair(x, k0, k1, {}, false, dst, 0, 0, false));
  }
  EXPECT_EQ(dst.abs().sum().item<double>(), 0.0);
  EXPECT_EQ(wrong.abs().sum().item<double>(), 0.0);
  ASSERT_TRUE(DirectConv3dParityPair(x, k0, k1, {}, false, dst, 0, 0, false));
  EXPECT_GT(dst.abs().sum().item<double>(), 0.0);
}

// The U-Net's three transposed convolutions in inference, where every parity pair runs in the
// kernel straight into its output (or skip sum), against ATen's conv_transpose3d in double.
TEST(DirectConv3dParityPair, TransposedConvolutionsEqualAtenInDouble) {
  const auto kernels = HostKernels();
  if (kernels.empty()) GTEST_SKIP() << "no AVX2/AVX-512 kernel on this CPU";
  torch::NoGradGuard no_grad;
  struct Shape {
    int64_t cin, cout, d, h, w;
  };
  // conv7, conv9, conv11 at small sizes; W = 3 and 10: masked tails.
  const std::vector<Shape> shapes = {{64, 32, 2, 2, 3}, {32, 16, 3, 4, 10}, {16, 8, 4, 4, 16}};
  for (const char* kernel : kernels) {
    ScopedEnv env("M3VS_CONV3D", kernel);
    for (const auto& s : shapes) {
      auto x = at::randn({1, s.cin, s.d, s.h, s.w});
      auto w = at::randn({s.cin, s.cout, 3, 3, 3}) * 0.1, b = at::randn({s.cout});
      const auto y =
          at::conv_transpose3d(x.to(at::kDouble), w.to(at::kDouble), b.to(at::kDouble), 2, 1, 1);
      EXPECT_ALLCLOSE(ConvTranspose3dStride2(x, w, b).to(at::kDouble), y, 1e-4, 1e-4)
          << kernel << " Cin " << s.cin;
      auto skip = at::randn({1, s.cout, 2 * s.d, 2 * s.h, 2 * s.w});
      const auto expected = skip.to(at::kDouble) + y.relu();
      ConvTranspose3dStride2ReluAdd(x, w, b, skip);
      EXPECT_ALLCLOSE(skip.to(at::kDouble), expected, 1e-4, 1e-4) << kernel << " Cin " << s.cin;
    }
  }
}

}  // namespace
}  // namespace m3vs::model
