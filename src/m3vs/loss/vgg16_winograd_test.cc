#include "m3vs/loss/vgg16_winograd.h"

#include <ATen/ATen.h>
#include <c10/core/GradMode.h>
#include <gtest/gtest.h>

#include <optional>
#include <vector>

#include "m3vs/loss/vgg16.h"
#include "m3vs/util/cpu_features.h"

#include "tests/testing.h"

namespace m3vs::loss {
namespace {

using m3vs::testing::ScopedEnv;

// The largest |got - want| as a fraction of want's largest magnitude.
double RelativeError(const at::Tensor& got, const at::Tensor& want) {
  return (got.to(at::kDouble) - want.to(at::kDouble)).abs().max().item<double>() /
         want.abs().max().item<double>();
}

// The steps' forward in float64 through ATen: conv + ReLU, or a 2x2 floor max pool.
std::vector<at::Tensor> Reference(at::Tensor x, const std::vector<VggStep>& steps) {
  std::vector<at::Tensor> taps;
  x = x.to(at::kDouble);
  for (const auto& s : steps) {
    x = s.weight.defined()
            ? at::relu(at::conv2d(x, s.weight.to(at::kDouble), s.bias.to(at::kDouble), 1, 1))
            : at::max_pool2d(x, {2, 2}, {2, 2});
    if (s.tap) taps.push_back(x);
  }
  return taps;
}

std::vector<VggStep> SmallStack() {
  auto conv = [](int64_t cin, int64_t cout, bool tap) {
    return VggStep{
        at::randn({cout, cin, 3, 3}) * (1.5 / std::sqrt(9.0 * cin)), at::randn({cout}) * 0.1, tap};
  };
  // A 3-channel first layer, then 16-channel multiples; a pool of an odd size (floor), taps at
  // two depths.
  return {conv(3, 16, false), conv(16, 32, true), {}, conv(32, 32, false), {}, conv(32, 48, true)};
}

TEST(VggWinograd, EqualsAtenInFloat64OnAStackWithOddSizes) {
  if (!VggWinogradEnabled()) GTEST_SKIP() << "built without oneDNN (see cmake/M3vsDependencies)";
  c10::NoGradGuard no_grad;
  const auto steps = SmallStack();
  const auto x = at::randn({2, 3, 22, 30});  // 22 -> 11 -> 5 along H
  VggWinograd runner;
  const auto got = runner.Run(x, steps);
  ASSERT_TRUE(got.has_value());
  const auto want = Reference(x, steps);
  ASSERT_EQ(got->size(), 2u);
  EXPECT_EQ((*got)[0].sizes(), (at::IntArrayRef{2, 32, 22, 30}));
  EXPECT_EQ((*got)[1].sizes(), (at::IntArrayRef{2, 48, 5, 7}));
  for (size_t i = 0; i < want.size(); ++i) {
    EXPECT_TRUE((*got)[i].is_contiguous(at::MemoryFormat::ChannelsLast)) << i;
    EXPECT_LT(RelativeError((*got)[i], want[i]), 1e-5) << "tap " << i;
  }
  if (__builtin_cpu_supports("avx512f")) {
    EXPECT_EQ(runner.winograd_convolutions(), 4) << "every convolution";
  }
  // One image at a time: the same values as the batch.
  const auto one = runner.Run(x.narrow(0, 1, 1), steps);
  ASSERT_TRUE(one.has_value());
  EXPECT_LT(RelativeError((*one)[1], (*got)[1].narrow(0, 1, 1)), 1e-6);
}

TEST(VggWinograd, UpdatedWeightsRebuildThePlan) {
  if (!VggWinogradEnabled()) GTEST_SKIP() << "built without oneDNN";
  c10::NoGradGuard no_grad;
  auto steps = SmallStack();
  const auto x = at::randn({1, 3, 16, 16});
  VggWinograd runner;
  ASSERT_TRUE(runner.Run(x, steps).has_value());
  steps[3].weight.mul_(-0.5);  // in place: same storage, new version
  steps[5].bias.add_(1.0);
  const auto got = runner.Run(x, steps);
  ASSERT_TRUE(got.has_value());
  EXPECT_LT(RelativeError((*got)[1], Reference(x, steps)[1]), 1e-5);
}

TEST(VggWinograd, DeclinesWhatItDoesNotRun) {
  VggWinograd runner;
  const auto steps = SmallStack();
  {
    ScopedEnv off("M3VS_VGG_WINOGRAD", "0");
    EXPECT_FALSE(VggWinogradEnabled());
    EXPECT_FALSE(runner.Run(at::randn({1, 3, 8, 8}), steps).has_value());
  }
  EXPECT_FALSE(runner.Run(at::randn({1, 3, 8, 8}, at::kDouble), steps).has_value());
  EXPECT_FALSE(runner.Run(at::randn({0, 3, 8, 8}), steps).has_value());
}

// VGG16 itself: the oneDNN path and ATen's agree with a float64 VGG16 to within float32
// rounding, and the oneDNN path is the one taken.
TEST(VggWinograd, Vgg16TapsEqualTheAtenPathAndFloat64) {
  if (!VggWinogradEnabled()) GTEST_SKIP() << "built without oneDNN";
  Vgg16 vgg = MakeVgg16(std::nullopt, 3);
  const auto images = at::rand({2, 3, 48, 64});
  c10::NoGradGuard no_grad;
  const std::vector<int> layers{8, 15, 22};
  const auto fast = vgg->forward(images, layers);
  if (__builtin_cpu_supports("avx512f")) {
    EXPECT_EQ(vgg->winograd().winograd_convolutions(), 10);
  }
  std::vector<at::Tensor> aten;
  {
    ScopedEnv off("M3VS_VGG_WINOGRAD", "0");
    aten = vgg->forward(images, layers);
  }
  vgg->to(at::kDouble);
  const auto exact = vgg->forward(images.to(at::kDouble), layers);
  for (size_t i = 0; i < layers.size(); ++i) {
    const double wino = RelativeError(fast[i], exact[i]), direct = RelativeError(aten[i], exact[i]);
    EXPECT_LT(wino, 2e-5) << "layer " << layers[i] << " (ATen float32: " << direct << ")";
    EXPECT_LT(direct, 2e-5) << "layer " << layers[i];
  }
}

// bf16 asked for: VGG16 is bf16 only where the CPU computes bf16 natively (else oneDNN would
// emulate it) and the float32 VGG16 is not the faster one (Winograd, on a CPU without AMX).
TEST(Vgg16, FreezesInBf16OnlyWhereTheCpuComputesItFaster) {
  for (const char* native : {"0", "1"}) {
    for (const char* winograd : {"0", "1"}) {
      ScopedEnv env("M3VS_CPU_BF16", native), env2("M3VS_VGG_WINOGRAD", winograd);
      Vgg16 vgg(1);
      FreezeVgg16(vgg, c10::Device(c10::kCPU), at::kBFloat16);
      const bool bf16 = std::string(native) == "1" && (!VggWinogradEnabled() || HostCpu().amx_bf16);
      const auto want = bf16 ? at::kBFloat16 : at::kFloat;
      for (const auto& p : vgg->parameters()) {
        EXPECT_EQ(p.scalar_type(), want)
            << "M3VS_CPU_BF16=" << native << " M3VS_VGG_WINOGRAD=" << winograd;
        EXPECT_FALSE(p.requires_grad());
      }
    }
  }
}

}  // namespace
}  // namespace m3vs::loss
