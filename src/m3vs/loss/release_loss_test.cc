// The release preset against a Python re-creation of the release's mvsnet_loss
// (tools/release_reference_loss.py), on one batch: every term, with the release's masks.
#include <ATen/ATen.h>
#include <gtest/gtest.h>
#include <torch/serialize.h>

#include <cstdlib>
#include <string>

#include "m3vs/loss/multi_metric_loss.h"
#include "m3vs/util/file_utils.h"

#include "tests/testing.h"

namespace m3vs::loss {
namespace {

bool PythonTorchAvailable() {
  return std::system("/usr/bin/python3 -c 'import torch' > /dev/null 2>&1") == 0;
}

// The dict the script wrote (torch.save of {name: tensor}).
c10::Dict<c10::IValue, c10::IValue> RunReference() {
  const auto dir = testing::CreateTestDir();
  const std::string cmd = "/usr/bin/python3 " +
                          (testing::SourceDir() / "tools" / "release_reference_loss.py").string() +
                          " " + dir.string() + " > /dev/null 2>&1";
  EXPECT_EQ(std::system(cmd.c_str()), 0) << cmd;
  const std::string bytes = ReadFileToString(dir / "release_loss.pt");
  return torch::pickle_load(std::vector<char>(bytes.begin(), bytes.end())).toGenericDict();
}

at::Tensor Get(const c10::Dict<c10::IValue, c10::IValue>& d, const std::string& name) {
  return d.at(name).toTensor();
}

double Value(const c10::Dict<c10::IValue, c10::IValue>& d, const std::string& name) {
  return Get(d, name).item<double>();
}

TEST(ReleaseLoss, PresetMatchesThePythonReleaseOnOneBatch) {
  if (!PythonTorchAvailable()) GTEST_SKIP() << "/usr/bin/python3 with torch not available";
  const auto ref = RunReference();
  VggFeatures features;
  features.layers = {8, 15, 22};
  features.maps = {Get(ref, "feat8"), Get(ref, "feat15"), Get(ref, "feat22")};
  LossInputs in;
  in.images = Get(ref, "imgs");
  in.intrinsics = Get(ref, "intrinsics");
  in.extrinsics = Get(ref, "extrinsics");
  in.depth = Get(ref, "depth");  // the initial depth: what the release's loss sees
  in.features = &features;
  const LossOptions release = LossOptions::Release();
  ASSERT_EQ(release.valid_mask, ValidMask::kRelease);
  const LossResult r = MultiMetricLoss(release).Compute(in);
  const auto near = [](double expected) { return 1e-4 * std::abs(expected) + 1e-6; };
  EXPECT_NEAR(r.photo.item<double>(), Value(ref, "photo"), near(Value(ref, "photo")));
  EXPECT_NEAR(r.ssim.item<double>(), Value(ref, "ssim"), near(Value(ref, "ssim")));
  EXPECT_NEAR(r.smooth.item<double>(), Value(ref, "smooth"), near(Value(ref, "smooth")));
  ASSERT_EQ(r.feature_per_layer.size(), 3u);
  const char* names[3] = {"feat8_loss", "feat15_loss", "feat22_loss"};
  for (int l = 0; l < 3; ++l) {
    EXPECT_NEAR(
        r.feature_per_layer[l].item<double>(), Value(ref, names[l]), near(Value(ref, names[l])))
        << names[l];
  }
  EXPECT_NEAR(r.feature.item<double>(), Value(ref, "perceptual"), near(Value(ref, "perceptual")));
  EXPECT_NEAR(r.total.item<double>(), Value(ref, "total"), near(Value(ref, "total")));

  // The masks matter on this batch (black source blocks, samples half outside): m3vs's
  // geometric masks give photo, SSIM and feature terms outside the tolerance above (> 5x).
  LossOptions geometric = release;
  geometric.valid_mask = ValidMask::kGeometric;
  const LossResult g = MultiMetricLoss(geometric).Compute(in);
  EXPECT_GT(std::abs(g.photo.item<double>() - Value(ref, "photo")), 5 * near(Value(ref, "photo")));
  EXPECT_GT(std::abs(g.ssim.item<double>() - Value(ref, "ssim")), 5 * near(Value(ref, "ssim")));
  EXPECT_GT(std::abs(g.feature.item<double>() - Value(ref, "perceptual")),
            5 * near(Value(ref, "perceptual")));
}

}  // namespace
}  // namespace m3vs::loss
