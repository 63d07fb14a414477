#include "m3vs/util/cpu_features.h"

#include <gtest/gtest.h>

namespace m3vs {
namespace {

TEST(CpuFeaturesTest, ParsesTheFirstProcessorsNameAndFlags) {
  const std::string text =
      "processor\t: 0\nvendor_id\t: AuthenticAMD\nmodel name\t: AMD EPYC 9R45\n"
      "flags\t\t: fpu sse2 avx2 avx512f avx512bw avx512_bf16 avx512_vnni\n\n"
      "processor\t: 1\nmodel name\t: Other\nflags\t\t: fpu amx_bf16\n";
  const CpuFeatures f = ParseCpuInfo(text);
  EXPECT_EQ(f.model_name, "AMD EPYC 9R45");
  EXPECT_TRUE(f.avx2);
  EXPECT_TRUE(f.avx512f);
  EXPECT_TRUE(f.avx512_bf16);
  EXPECT_FALSE(f.amx_bf16);  // only the second processor lists it
  EXPECT_EQ(f.ToString(), "AMD EPYC 9R45 (avx2 avx512f avx512_bf16, no amx_bf16)");
}

TEST(CpuFeaturesTest, FlagNamesMatchWholeWords) {
  // "avx512_bf16_extra" or "xavx2" must not count as the flags themselves.
  const CpuFeatures f = ParseCpuInfo("model name : X\nflags : xavx2 avx512_bf16_extra amx_bf16\n");
  EXPECT_FALSE(f.avx2);
  EXPECT_FALSE(f.avx512_bf16);
  EXPECT_TRUE(f.amx_bf16);
  EXPECT_EQ(ParseCpuInfo("").ToString(),
            "unknown CPU (none of avx2/avx512, no avx2 avx512f avx512_bf16 amx_bf16)");
}

}  // namespace
}  // namespace m3vs
