// bf16 inference against float32 with the shipped synthetic model on a synthetic scan (issue 6:
// bf16 depth within 0.5 depth intervals of float32 depth for 99% of the pixels).
#include <gtest/gtest.h>
#include <torch/csrc/autograd/grad_mode.h>

#include <cstdio>

#include "m3vs/data/scan_dataset.h"
#include "m3vs/infer/depth_inference.h"
#include "m3vs/synth/synthesize.h"

#include "tests/testing.h"

namespace m3vs {
namespace {

namespace fs = std::filesystem;

// Share of pixels where |a - b| <= tolerance.
double ShareWithin(const at::Tensor& a, const at::Tensor& b, double tolerance) {
  return (a - b).abs().le(tolerance).to(at::kDouble).mean().item<double>();
}

TEST(Precision, BFloat16DepthWithinHalfAnIntervalOfFloat32) {
  const fs::path model_path = testing::SourceDir() / "models" / "m3vs-synthetic.ckpt";
  ASSERT_TRUE(fs::exists(model_path)) << model_path;
  const fs::path dir = testing::CreateTestDir();
  synth::SynthOptions so;
  so.layout = synth::SynthLayout::kScan;
  so.width = 320;
  so.height = 256;
  so.rig.num_views = 5;
  so.seed = 7;
  so.progress = false;
  synth::Synthesize(so, dir);

  data::ScanDatasetOptions d;
  d.scans = {dir / "scan1"};
  d.views.num_views = 3;
  d.views.num_depth = 48;
  d.views.interval_scale = 4.24;  // the demo's: 48 planes of 10.6 mm
  d.views.load_depth_gt = false;
  data::ScanDataset dataset(d);
  ASSERT_GE(dataset.size(), 3);

  auto net = infer::LoadInferenceModel(model_path);
  net->eval();
  torch::InferenceMode inference;
  for (int64_t i = 0; i < 3; ++i) {
    const geometry::ViewBatch b = data::Collate({dataset.Get(i)}).views;
    const double interval =
        (b.depth_values[0][1] - b.depth_values[0][0]).item<double>();  // 10.6 mm
    auto run = [&](model::Precision precision) {
      auto o = net->options();
      o.precision = precision;
      net->SetOptions(o);
      return net->forward(b);
    };
    const auto fp32 = run(model::Precision::kFloat32);
    const auto bf16 = run(model::Precision::kBFloat16);
    const double initial = ShareWithin(bf16.depth, fp32.depth, 0.5 * interval);
    const double refined = ShareWithin(bf16.refined_depth, fp32.refined_depth, 0.5 * interval);
    std::printf("view %lld: within 0.5 interval: initial %.4f, refined %.4f\n",
                static_cast<long long>(i),
                initial,
                refined);
    EXPECT_GE(initial, 0.99);
    EXPECT_GE(refined, 0.99);
  }
}

}  // namespace
}  // namespace m3vs
