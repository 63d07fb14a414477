// --precision auto (issue 15): bf16 only where the hardware computes it natively, and the
// M3VS_CPU_BF16 override that forces either answer.
#include "m3vs/model/precision.h"

#include <ATen/ATen.h>
#include <c10/core/InferenceMode.h>
#include <gtest/gtest.h>

#include <cstdlib>
#include <optional>
#include <string>

#include "m3vs/model/checkpoint.h"
#include "m3vs/model/m3vsnet.h"
#include "m3vs/util/cpu_features.h"
#include "m3vs/util/errors.h"

#include "tests/testing.h"

namespace m3vs::model {
namespace {

// Sets M3VS_CPU_BF16 for one scope and restores the previous value.
class ScopedBf16Override : public m3vs::testing::ScopedEnv {
 public:
  explicit ScopedBf16Override(const char* value) : ScopedEnv("M3VS_CPU_BF16", value) {}
};

TEST(PrecisionTest, ParseAndToStringRoundTrip) {
  for (auto p : {Precision::kAuto, Precision::kFloat32, Precision::kBFloat16, Precision::kFloat16})
    EXPECT_EQ(ParsePrecision(ToString(p)), p);
  EXPECT_THROW(ParsePrecision("fp8"), InvalidArgument);
  EXPECT_EQ(UNetDtype(Precision::kBFloat16), at::kBFloat16);
  EXPECT_EQ(UNetDtype(Precision::kFloat32), at::kFloat);
}

TEST(PrecisionTest, AutoFollowsTheCpuFlagAndItsOverride) {
  {
    ScopedBf16Override off("0");
    EXPECT_FALSE(HostHasNativeBf16());
    EXPECT_EQ(ResolvePrecision(Precision::kAuto, c10::DeviceType::CPU), Precision::kFloat32);
  }
  {
    ScopedBf16Override on("1");
    EXPECT_TRUE(HostHasNativeBf16());
    EXPECT_EQ(ResolvePrecision(Precision::kAuto, c10::DeviceType::CPU), Precision::kBFloat16);
  }
  {
    ScopedBf16Override off("0");  // CUDA computes bf16 natively whatever the CPU has
    EXPECT_EQ(ResolvePrecision(Precision::kAuto, c10::DeviceType::CUDA), Precision::kBFloat16);
    // Explicit choices are kept (bf16 without native support only warns).
    EXPECT_EQ(ResolvePrecision(Precision::kBFloat16, c10::DeviceType::CPU), Precision::kBFloat16);
    EXPECT_EQ(ResolvePrecision(Precision::kFloat32, c10::DeviceType::CPU), Precision::kFloat32);
  }
  {
    unsetenv("M3VS_CPU_BF16");  // without the override: the host's own flags decide
    const bool native = HostCpu().avx512_bf16 || HostCpu().amx_bf16;
    EXPECT_EQ(ResolvePrecision(Precision::kAuto, c10::DeviceType::CPU),
              native ? Precision::kBFloat16 : Precision::kFloat32);
  }
}

// The model built with kAuto runs exactly the resolved precision: with the CPU's bf16 flag forced
// off it is the fp32 model bit for bit, forced on the bf16 model.
TEST(PrecisionTest, AutoModelRunsTheResolvedPrecision) {
  at::manual_seed(5);
  const int64_t b = 1, v = 3, h = 64, w = 64, d = 16;
  auto images = at::rand({b, v, 3, h, w});
  auto k = at::tensor({0.8f * w, 0.0f, w / 2.0f, 0.0f, 0.8f * w, h / 2.0f, 0.0f, 0.0f, 1.0f});
  auto intrinsics = k.view({1, 1, 3, 3}).expand({b, v, 3, 3}).contiguous();
  auto extrinsics = at::eye(4).view({1, 1, 4, 4}).repeat({b, v, 1, 1});
  for (int64_t i = 0; i < v; ++i) extrinsics.select(1, i)[0][0][3] = -0.1f * i;
  auto depth_values = at::linspace(2.0, 4.0, d).view({1, d});

  M3vsNetOptions options;
  options.normal_depth = false;
  M3vsNet reference(options);
  reference->eval();
  const StateDict weights = GetStateDict(*reference);
  auto depth_with = [&](Precision p) {
    M3vsNetOptions o = options;
    o.precision = p;
    M3vsNet net(o);
    LoadStateDict(*net, weights);
    net->eval();
    c10::InferenceMode guard;
    return std::make_pair(net->options().precision,
                          net->forward({images, intrinsics, extrinsics, depth_values}).depth);
  };
  const auto fp32 = depth_with(Precision::kFloat32).second;
  const auto bf16 = depth_with(Precision::kBFloat16).second;
  ASSERT_FALSE(at::equal(fp32, bf16));  // the two precisions are distinguishable here
  {
    ScopedBf16Override off("0");
    const auto [resolved, depth] = depth_with(Precision::kAuto);
    EXPECT_EQ(resolved, Precision::kFloat32);
    EXPECT_TRUE(at::equal(depth, fp32));
  }
  {
    ScopedBf16Override on("1");
    const auto [resolved, depth] = depth_with(Precision::kAuto);
    EXPECT_EQ(resolved, Precision::kBFloat16);
    EXPECT_TRUE(at::equal(depth, bf16));
  }
}

}  // namespace
}  // namespace m3vs::model
