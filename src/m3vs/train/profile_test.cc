#include "m3vs/train/profile.h"

#include <string>
#include <vector>

#include "m3vs/train/machine_peaks.h"
#include "m3vs/util/errors.h"

#include "tests/testing.h"

#ifdef M3VS_HAVE_NLOHMANN_JSON
#include <nlohmann/json.hpp>
#endif

namespace m3vs::train {
namespace {

ProfileOptions Tiny(ProfileMode mode) {
  ProfileOptions o;
  o.mode = mode;
  o.width = o.height = 64;
  o.num_depth = 8;
  o.warmup = 0;
  o.iterations = 1;
  return o;
}

void ExpectStages(const ProfileResult& r, const std::vector<std::string>& names) {
  ASSERT_EQ(r.stages.size(), names.size());
  for (size_t i = 0; i < names.size(); ++i) {
    EXPECT_EQ(r.stages[i].name, names[i]);
    EXPECT_GT(r.stages[i].seconds, 0) << names[i];
    EXPECT_GT(r.stages[i].gflop, 0) << names[i];
  }
  EXPECT_GT(r.full_seconds, 0);
  EXPECT_GT(r.stage_sum_seconds, 0);
  EXPECT_EQ(r.parameters, 679409);
}

void ExpectJsonStages(const ProfileResult& r) {
  const std::string json = ToJson(r);
#ifdef M3VS_HAVE_NLOHMANN_JSON
  const auto j = nlohmann::json::parse(json);
  ASSERT_EQ(j.at("stages").size(), r.stages.size());
  for (size_t i = 0; i < r.stages.size(); ++i) {
    EXPECT_EQ(j["stages"][i]["name"].get<std::string>(), r.stages[i].name);
    EXPECT_NEAR(j["stages"][i]["gflop"].get<double>(), r.stages[i].gflop, 1e-5 * r.stages[i].gflop);
  }
  EXPECT_EQ(j["config"]["mode"].get<std::string>(), ToString(r.options.mode));
  EXPECT_EQ(j["config"]["width"].get<int64_t>(), r.options.width);
  EXPECT_EQ(j["peak_rss_bytes"].get<int64_t>(), r.peak_rss_bytes);
#else
  for (const auto& s : r.stages) {
    EXPECT_NE(json.find("\"name\":\"" + s.name + "\""), std::string::npos) << s.name;
  }
#endif
}

TEST(ProfileTest, InferenceHasEveryStage) {
  const ProfileResult r = RunProfile(Tiny(ProfileMode::kInference));
  ExpectStages(r, {"features", "cost_volume", "regularization", "head", "normal_depth"});
  // 64x64 -> a 16x16 grid, D = 8: n0 = 2048 voxels; 2 * 27 * 376 MACs per level-0 voxel.
  EXPECT_DOUBLE_EQ(r.Find("regularization")->gflop, 2.0 * 27 * 376 * 2048 / 1e9);
  EXPECT_FALSE(r.Find("regularization")->gflop_estimated);
  EXPECT_TRUE(r.Find("cost_volume")->gflop_estimated);
  ExpectJsonStages(r);
}

TEST(ProfileTest, TrainStepHasEveryStage) {
  const ProfileResult r = RunProfile(Tiny(ProfileMode::kTrainStep));
  ExpectStages(r,
               {"features",
                "cost_volume",
                "regularization",
                "head",
                "normal_depth",
                "vgg_features",
                "loss_photo",
                "loss_ssim",
                "loss_smooth",
                "loss_feature",
                "backward",
                "optimizer"});
  ExpectJsonStages(r);
}

// Without the staged pass only the real call is timed; bf16 training runs (master weights).
TEST(ProfileTest, RealCallOnlyAndBFloat16Training) {
  ProfileOptions o = Tiny(ProfileMode::kTrainStep);
  o.staged = false;
  o.precision = model::Precision::kBFloat16;
  const ProfileResult r = RunProfile(o);
  EXPECT_TRUE(r.stages.empty());
  EXPECT_GT(r.full_seconds, 0);
  EXPECT_GT(r.full_gflop, 0);
  EXPECT_GT(r.peak_rss_bytes, 0);
}

TEST(ProfileTest, AnalyticCountsMatchTheRelease) {
  // Pyramid features: 7640 MACs per image pixel (conv0..conv14, feature_net.cc).
  EXPECT_DOUBLE_EQ(FeatureNetGflop(model::FeatureNetKind::kRelease, 640, 512),
                   2.0 * 7640 * 640 * 512 / 1e9);
  // VGG16 up to relu4_3: 278,208 MACs per pixel (10 convs over 4 scales).
  EXPECT_DOUBLE_EQ(Vgg16Gflop(640, 512, 22), 2.0 * 278208 * 640 * 512 / 1e9);
  // The release's 95 GFLOP forward at 640x512, D = 192, V = 3, 84% of it in the 3-D U-Net.
  const double unet = CostRegNetGflop(192, 128, 160);
  const double total = 3 * FeatureNetGflop(model::FeatureNetKind::kRelease, 640, 512) + unet;
  EXPECT_NEAR(total, 95, 0.5);
  EXPECT_NEAR(unet / total, 0.84, 0.005);
}

TEST(ProfileTest, RejectsBadSizes) {
  ProfileOptions o = Tiny(ProfileMode::kInference);
  o.width = 100;
  EXPECT_THROW(o.Check(), InvalidArgument);
  o = Tiny(ProfileMode::kInference);
  o.num_depth = 12;
  EXPECT_THROW(RunProfile(o), InvalidArgument);
}

}  // namespace
}  // namespace m3vs::train

namespace m3vs::train {
namespace {

// The % columns' yardstick is the fastest fp32 rate measured, whichever kernel gave it.
TEST(MachinePeaksTest, Fp32PeakIsTheFastestFp32Rate) {
  MachinePeaks p;
  p.sgemm_gflops = 207.5;
  p.conv2d_gflops = 411.7;
  p.conv3d_gflops = 382.7;
  p.bf16_matmul_gflops = 762.0;  // not fp32: never the peak
  EXPECT_DOUBLE_EQ(p.Fp32PeakGflops(), 411.7);
  p.conv3d_gflops = 500.0;
  EXPECT_DOUBLE_EQ(p.Fp32PeakGflops(), 500.0);
  EXPECT_NE(p.ToString().find("fp32 peak         500.0 GFLOP/s"), std::string::npos)
      << p.ToString();
#ifdef M3VS_HAVE_NLOHMANN_JSON
  EXPECT_DOUBLE_EQ(nlohmann::json::parse(p.ToJson()).at("fp32_peak_gflops").get<double>(), 500.0);
#endif
}

}  // namespace
}  // namespace m3vs::train
