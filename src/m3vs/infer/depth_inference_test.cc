#include "m3vs/infer/depth_inference.h"

#include <ATen/ATen.h>
#include <opencv2/core.hpp>
#include <torch/optim/adam.h>

#include "m3vs/data/scan_dataset.h"
#include "m3vs/io/image.h"
#include "m3vs/io/layout.h"
#include "m3vs/io/mvsnet_cam.h"
#include "m3vs/io/pfm.h"
#include "m3vs/model/checkpoint.h"
#include "m3vs/train/checkpoint.h"
#include "m3vs/util/errors.h"

#include "tests/testing.h"

namespace m3vs::infer {
namespace {

// Two random samples of one scan, 64x96 images, D = 8.
class RandomDataset : public data::MvsDataset {
 public:
  int64_t size() const override { return 2; }
  data::MvsSample Get(int64_t index) const override {
    data::MvsSample s;
    s.images = at::rand({3, 3, 64, 96});
    s.intrinsics = at::tensor({80.0f, 0.0f, 48.0f, 0.0f, 80.0f, 32.0f, 0.0f, 0.0f, 1.0f})
                       .view({1, 3, 3})
                       .repeat({3, 1, 1});
    s.extrinsics = at::eye(4).repeat({3, 1, 1});
    s.extrinsics[1][0][3] = -0.1f;
    s.extrinsics[2][0][3] = 0.1f;
    s.depth_values = at::linspace(2.0, 4.0, 8);
    s.scan = "scanX";
    s.ref_view = static_cast<int>(index) + 5;
    return s;
  }
  std::string Describe(int64_t index) const override { return "ref " + std::to_string(index); }
};

TEST(InferTest, WritesDepthConfidenceNormalsAndPreviews) {
  const auto dir = testing::CreateTestDir();
  model::M3vsNet net;
  RandomDataset dataset;
  InferOptions o;
  o.show_progress = false;
  o.tile_size = 8;
  const auto summary = InferDataset(net, dataset, dir, o, /*per_scan_folders=*/true);
  EXPECT_EQ(summary.views, 2);
  const auto depth = io::ReadPfm(dir / "scanX/depth_est/00000006.pfm");
  EXPECT_EQ(depth.rows, 16);
  EXPECT_EQ(depth.cols, 24);
  EXPECT_EQ(depth.type(), CV_32FC1);
  double lo = 0, hi = 0;
  cv::minMaxLoc(depth, &lo, &hi);
  EXPECT_GE(lo, 2.0 - 1e-4);
  EXPECT_LE(hi, 4.0 + 1e-4);
  EXPECT_EQ(io::ReadPfm(dir / "scanX/confidence/00000005.pfm").type(), CV_32FC1);
  EXPECT_EQ(io::ReadPfm(dir / "scanX/normal/00000005.pfm").type(), CV_32FC3);
  EXPECT_TRUE(std::filesystem::exists(dir / "scanX/preview/00000005_depth.png"));
  // The depth map's camera: without data::AssembleSample's ref_camera, from the float tensors
  // (K / 4 for the 24x16 map, identity extrinsic, the hypotheses as depth line).
  const io::MvsCamera cam = io::ReadMvsCamera(io::DepthsLayout{dir / "scanX"}.CameraPath(6));
  EXPECT_DOUBLE_EQ(cam.K(0, 0), 20.0);
  EXPECT_DOUBLE_EQ(cam.K(0, 2), 12.0);
  EXPECT_DOUBLE_EQ(cam.K(1, 2), 8.0);
  EXPECT_TRUE(cam.cam_from_world.isIdentity());
  EXPECT_NEAR(cam.depth_min, 2.0, 1e-6);
  EXPECT_NEAR(cam.depth_interval, 2.0 / 7, 1e-6);
  EXPECT_EQ(cam.depth_num, 8.0);
}

// A scan whose 100x70 images the dataset crops to 96x64 at (2, 3): the written camera is the
// scan cam cropped and scaled to the 24x16 depth map, in double, with the cam's own depth line.
TEST(InferTest, WritesTheDepthMapsCameraOfACroppedScan) {
  const auto dir = testing::CreateTestDir();
  const io::ScanLayout scan{dir / "scan"};
  io::PairFile pairs;
  pairs.views = {{0, {{1, 1.0}}}, {1, {{0, 1.0}}}};
  io::WritePairFile(scan.PairPath(), pairs);
  std::vector<io::MvsCamera> cams(2);
  for (int v = 0; v < 2; ++v) {
    cams[v].cam_from_world(0, 3) = 0.1 * v + 0.123456789012345;
    cams[v].K << 90.123456789, 0, 50.0625, 0, 91.5, 35.3, 0, 0, 1;
    cams[v].depth_min = 2;
    cams[v].depth_interval = 0.25;
    cams[v].depth_num = 8;
    io::WriteMvsCamera(scan.CameraPath(v), cams[v]);
    io::WriteImage(scan.root / "images" / (io::ViewFileStem(v) + ".png"),
                   cv::Mat(70, 100, CV_8UC3, cv::Scalar(40 + 50 * v, 90, 160)));
  }
  data::ScanDatasetOptions so;
  so.scans = {scan.root};
  so.views.num_views = 2;
  so.views.num_depth = 8;
  const data::ScanDataset dataset(so);
  model::M3vsNet net;
  InferOptions o;
  o.show_progress = false;
  o.write_previews = false;
  InferDataset(net, dataset, dir / "out", o);
  const io::DepthsLayout out{dir / "out"};
  for (int v = 0; v < 2; ++v) {
    ASSERT_EQ(io::ReadPfm(out.DepthPath(v)).size(), cv::Size(24, 16));
    const io::MvsCamera cam = io::ReadMvsCamera(out.CameraPath(v));
    const io::MvsCamera expected = cams[v].Cropped(2, 3).Scaled(0.25, 0.25);
    EXPECT_TRUE(cam.K == expected.K) << cam.K << "\n" << expected.K;
    EXPECT_TRUE(cam.cam_from_world == cams[v].cam_from_world);
    EXPECT_EQ(cam.depth_min, 2);
    EXPECT_EQ(cam.depth_interval, 0.25);
    EXPECT_EQ(cam.depth_num, 8);
    EXPECT_FALSE(cam.depth_max.has_value());
  }
}

TEST(InferTest, RefinedOutputDiffersFromInitial) {
  const auto dir = testing::CreateTestDir();
  model::M3vsNet net;
  RandomDataset dataset;
  InferOptions o;
  o.show_progress = false;
  o.write_previews = false;
  InferDataset(net, dataset, dir / "a", o);
  o.depth_output = DepthOutput::kRefined;
  InferDataset(net, dataset, dir / "b", o);
  const auto a = io::ReadPfm(dir / "a/depth_est/00000005.pfm");
  const auto b = io::ReadPfm(dir / "b/depth_est/00000005.pfm");
  EXPECT_GT(cv::norm(a, b, cv::NORM_INF), 0.0);
}

TEST(InferTest, LoadsEveryCheckpointFormat) {
  const auto dir = testing::CreateTestDir();
  model::M3vsNetOptions plain;
  plain.feature_net = model::FeatureNetKind::kPlain;
  model::M3vsNet net(plain);
  // Native.
  model::SaveCheckpoint(dir / "model.m3vs", net);
  EXPECT_EQ(LoadInferenceModel(dir / "model.m3vs")->options().feature_net,
            model::FeatureNetKind::kPlain);
  // Release-style state dict: options from the fallback.
  model::WriteStateDict(dir / "sd.pt", model::GetStateDict(*net));
  EXPECT_THROW(LoadInferenceModel(dir / "sd.pt"), CheckpointError);  // pyramid fallback
  EXPECT_EQ(LoadInferenceModel(dir / "sd.pt", plain)->options().feature_net,
            model::FeatureNetKind::kPlain);
  // Training checkpoint: options from its train state.
  torch::optim::Adam adam(net->parameters(), torch::optim::AdamOptions(1e-3));
  train::TrainState state;
  state.model_options = "feature_net=plain normal_depth=1 alpha1=0.1";
  state.rng_state = train::CaptureRngState();
  train::SaveCheckpoint(dir / "step_00000001.ckpt", *net, adam, state);
  auto loaded = LoadInferenceModel(dir / "step_00000001.ckpt");
  EXPECT_EQ(loaded->options().feature_net, model::FeatureNetKind::kPlain);
  auto a = model::GetStateDict(*net), b = model::GetStateDict(*loaded);
  ASSERT_EQ(a.size(), b.size());
  for (size_t i = 0; i < a.size(); ++i) EXPECT_TRUE(at::equal(a[i].second, b[i].second));
}

TEST(InferTest, RejectsBadOptions) {
  InferOptions o;
  o.device = "tpu";
  EXPECT_THROW(o.Check(), InvalidArgument);
  o.device = "cpu";
  o.tile_size = 12;
  EXPECT_THROW(o.Check(), InvalidArgument);
}

}  // namespace
}  // namespace m3vs::infer
