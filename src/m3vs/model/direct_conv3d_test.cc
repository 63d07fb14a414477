#include "m3vs/model/direct_conv3d.h"

#include <ATen/ATen.h>
#include <torch/csrc/autograd/grad_mode.h>

#include <vector>

#include "m3vs/model/cost_regularization.h"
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

}  // namespace
}  // namespace m3vs::model
