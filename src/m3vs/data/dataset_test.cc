#include <ATen/Functions.h>
#include <gtest/gtest.h>
#include <opencv2/core.hpp>

#include <cmath>
#include <cstdio>
#include <filesystem>
#include <set>
#include <string>

#include "m3vs/data/blendedmvs_dataset.h"
#include "m3vs/data/dtu_dataset.h"
#include "m3vs/data/mixed_dataset.h"
#include "m3vs/data/scan_dataset.h"
#include "m3vs/io/colmap_import.h"
#include "m3vs/io/image.h"
#include "m3vs/io/layout.h"
#include "m3vs/io/mvsnet_cam.h"
#include "m3vs/io/pfm.h"
#include "m3vs/util/errors.h"
#include "m3vs/util/file_utils.h"

#include "tests/fixtures/colmap_test_scene.h"
#include "tests/testing.h"

namespace m3vs::data {
namespace {
namespace fs = std::filesystem;

constexpr int kViews = 5;

io::MvsCamera MakeCam(int view, double f, double cx, double cy) {
  io::MvsCamera cam;
  cam.cam_from_world(0, 3) = 10.0 * view;  // distinguishable extrinsics
  cam.cam_from_world(1, 3) = -1.0;
  cam.K << f, 0, cx, 0, f * 1.01, cy, 0, 0, 1;
  cam.depth_min = 425.0;
  cam.depth_interval = 2.5;
  return cam;
}

io::PairFile MakePairs(int n) {
  io::PairFile pairs;
  for (int i = 0; i < n; ++i) {
    io::ViewPair p{i, {}};
    for (int k = 1; k < n; ++k) p.sources.emplace_back((i + k) % n, 100.0 - k);
    pairs.views.push_back(p);
  }
  return pairs;
}

// A DTU training layout: scans "scan1", "scan4"; 5 views; 7 lights; 128x96 images whose red
// channel encodes (view, light) and green the scan; 32x24 GT depths; depth_visual masks.
fs::path WriteDtuTraining(const fs::path& root) {
  const io::TrainingLayout layout{root};
  io::WritePairFile(layout.PairPath(), MakePairs(kViews));
  for (int v = 0; v < kViews; ++v)
    io::WriteMvsCamera(layout.CameraPath(v), MakeCam(v, 40.0, 16.5, 12.25));
  const std::vector<std::string> scans = {"scan1", "scan4"};
  WriteStreamAtomically(layout.ListPath("train"),
                        [&](std::ostream& out) { out << "scan1\nscan4\n"; });
  for (int s = 0; s < 2; ++s) {
    for (int v = 0; v < kViews; ++v) {
      for (int light = 0; light < 7; ++light) {
        const cv::Mat image(96, 128, CV_8UC3, cv::Scalar(20 * v + light, 50 * s + 1, 7));
        io::WriteImage(layout.ImagePath(scans[s], v, light), image);
      }
      cv::Mat depth(24, 32, CV_32FC1);
      cv::randu(depth, 420.0f, 560.0f);
      depth.at<float>(0, 0) = 0.0f;
      io::WritePfm(layout.DepthPath(scans[s], v), depth);
      cv::Mat visual(24, 32, CV_8UC1);
      cv::randu(visual, 0, 2);
      visual *= 255;
      io::WriteImage(layout.DepthMaskPath(scans[s], v), visual);
    }
  }
  return root;
}

// A list file outside the root, with a name that is no split name, is read as given (it used to
// be reduced to its stem and looked for as root/<stem>.txt).
TEST(DtuTrainingDataset, ReadsAListFileOutsideTheRoot) {
  const fs::path dir = m3vs::testing::CreateTestDir();
  const fs::path root = WriteDtuTraining(dir / "dtu");
  WriteStreamAtomically(dir / "lists" / "my scans.list",
                        [&](std::ostream& out) { out << "# only one\nscan4\n"; });
  DtuTrainingOptions options;
  options.root = root;
  options.list_file = dir / "lists" / "my scans.list";
  const DtuTrainingDataset dataset(options);
  EXPECT_EQ(dataset.scans(), (std::vector<std::string>{"scan4"}));
  EXPECT_EQ(dataset.size(), kViews * 7);
  options.list_file = dir / "lists" / "missing.list";
  EXPECT_THROW(DtuTrainingDataset{options}, IoError);
}

TEST(DtuTrainingDataset, SamplesShapesSourcesLightsAndScaledK) {
  const fs::path root = WriteDtuTraining(m3vs::testing::CreateTestDir());
  DtuTrainingOptions options;
  options.root = root;
  options.views.num_depth = 48;
  const DtuTrainingDataset dataset(options);
  ASSERT_EQ(dataset.size(), 2 * kViews * 7);  // every light
  // Order: scan, then reference (pair.txt order), then light.
  const int64_t index = (1 * kViews + 3) * 7 + 4;
  EXPECT_EQ(dataset.Describe(index), "scan4 ref 3 light 4");
  const MvsSample s = dataset.Get(index);
  CheckSample(s);
  EXPECT_EQ(s.scan, "scan4");
  EXPECT_EQ(s.ref_view, 3);
  EXPECT_EQ(s.light, 4);
  EXPECT_EQ(s.src_views, (std::vector<int>{4, 0}));  // the first V - 1 = 2 of pair.txt
  ASSERT_EQ(s.images.sizes(), (at::IntArrayRef{3, 3, 96, 128}));
  const int views[3] = {3, 4, 0};
  for (int v = 0; v < 3; ++v) {
    EXPECT_FLOAT_EQ(s.images[v][0][10][20].item<float>(), (20 * views[v] + 4) / 255.0f);
    EXPECT_FLOAT_EQ(s.images[v][1][10][20].item<float>(), 51 / 255.0f);
    EXPECT_FLOAT_EQ(s.extrinsics[v][0][3].item<float>(), 10.0f * views[v]);
  }
  // K for the images = 4 x the stored 1/4-grid K.
  EXPECT_FLOAT_EQ(s.intrinsics[1][0][0].item<float>(), 160.0f);
  EXPECT_FLOAT_EQ(s.intrinsics[1][1][1].item<float>(), static_cast<float>(4 * 40.0 * 1.01));
  EXPECT_FLOAT_EQ(s.intrinsics[1][0][2].item<float>(), 66.0f);
  EXPECT_FLOAT_EQ(s.intrinsics[1][1][2].item<float>(), 49.0f);
  EXPECT_FLOAT_EQ(s.intrinsics[1][2][2].item<float>(), 1.0f);
  // Depth hypotheses: 425 + k * 2.5 * 1.06.
  ASSERT_EQ(s.depth_values.size(0), 48);
  EXPECT_FLOAT_EQ(s.depth_values[47].item<float>(), static_cast<float>(425 + 47 * 2.65));
  // GT depth at 1/4, equal to the file; mask = the range rule.
  const cv::Mat depth = io::ReadPfm(io::TrainingLayout{root}.DepthPath("scan4", 3));
  const at::Tensor expected = DepthToTensor(depth);
  EXPECT_TRUE(s.depth_gt.equal(expected));
  const float lo = s.depth_values[1].item<float>(), hi = s.depth_values[46].item<float>();
  EXPECT_TRUE(s.mask.equal(((expected > lo) & (expected < hi)).to(at::kFloat)));
  EXPECT_GT(s.mask.sum().item<float>(), 0.0f);
  EXPECT_LT(s.mask.sum().item<float>(), 24 * 32);
}

TEST(DtuTrainingDataset, ResizeCropAndDepthVisualMask) {
  const fs::path root = WriteDtuTraining(m3vs::testing::CreateTestDir());
  DtuTrainingOptions options;
  options.root = root;
  options.scans = {"scan1"};
  options.lights = {3};
  options.views.num_views = 4;
  options.mask_rule = MaskRule::kDepthVisual;
  options.views.resolution.max_width = 64;  // 128x96 -> 64x48 -> crop 64x32 at y0 = 8
  const DtuTrainingDataset dataset(options);
  ASSERT_EQ(dataset.size(), kViews);
  const MvsSample s = dataset.Get(2);
  EXPECT_EQ(s.src_views, (std::vector<int>{3, 4, 0}));
  ASSERT_EQ(s.images.sizes(), (at::IntArrayRef{4, 3, 32, 64}));
  EXPECT_FLOAT_EQ(s.intrinsics[0][0][0].item<float>(), 80.0f);         // 40 * 4 * 0.5
  EXPECT_FLOAT_EQ(s.intrinsics[0][0][2].item<float>(), 33.0f);         // 16.5 * 2
  EXPECT_FLOAT_EQ(s.intrinsics[0][1][2].item<float>(), 24.5f - 8.0f);  // 12.25 * 2 - 8
  ASSERT_EQ(s.depth_gt.sizes(), (at::IntArrayRef{8, 16}));
  const io::TrainingLayout layout{root};
  const cv::Mat depth = io::ReadPfm(layout.DepthPath("scan1", 2));
  const cv::Mat visual = io::ReadImage(layout.DepthMaskPath("scan1", 2), io::ImageColor::kGray);
  for (int v = 0; v < 8; ++v) {
    for (int u = 0; u < 16; ++u) {
      // depth pixel = 0.25 * (4 u + x0) / 0.5, 0.25 * (4 v + 8) / 0.5
      ASSERT_EQ(s.depth_gt[v][u].item<float>(), depth.at<float>(2 * v + 4, 2 * u));
      ASSERT_EQ(s.mask[v][u].item<float>(), visual.at<uchar>(2 * v + 4, 2 * u) > 127 ? 1.0f : 0.0f);
    }
  }
}

TEST(DtuTrainingDataset, MissingFilesNameTheFile) {
  const fs::path root = WriteDtuTraining(m3vs::testing::CreateTestDir());
  const io::TrainingLayout layout{root};
  fs::remove(layout.ImagePath("scan1", 2, 0));
  DtuTrainingOptions options;
  options.root = root;
  const DtuTrainingDataset dataset(options);
  try {
    dataset.Get((0 * kViews + 2) * 7 + 0);
    FAIL() << "expected IoError";
  } catch (const IoError& e) {
    EXPECT_NE(std::string(e.what()).find("rect_003_0_r5000.png"), std::string::npos) << e.what();
  }
  fs::remove(layout.CameraPath(4));
  EXPECT_THROW(DtuTrainingDataset{options}, IoError);
  options.split = "val";  // no val.txt
  EXPECT_THROW(DtuTrainingDataset{options}, IoError);
  options.split = "bogus";
  EXPECT_THROW(DtuTrainingDataset{options}, InvalidArgument);
}

// A scan folder: 4 views of 100x70 PNG, full-resolution K, GT depth for views 0..2 only.
void WriteScan(const fs::path& dir) {
  const io::ScanLayout layout{dir};
  io::WritePairFile(layout.PairPath(), MakePairs(4));
  for (int v = 0; v < 4; ++v) {
    io::MvsCamera cam = MakeCam(v, 120.0, 50.0, 35.0);
    cam.depth_num = 100;
    cam.depth_max = 500.0;
    io::WriteMvsCamera(layout.CameraPath(v), cam);
    cv::Mat image(70, 100, CV_8UC3);
    cv::randu(image, 0, 255);
    char name[32];
    std::snprintf(name, sizeof(name), "%08d.png", v);
    io::WriteImage(dir / "images" / name, image);
    if (v < 3) {
      cv::Mat depth(70, 100, CV_32FC1);
      cv::randu(depth, 0.0f, 600.0f);
      io::WritePfm(layout.GtDepthPath(v), depth);
    }
  }
}

TEST(ScanDataset, EveryViewIsAReferenceWithCropAndOptionalGt) {
  const fs::path root = m3vs::testing::CreateTestDir();
  WriteScan(root / "scan10");
  WriteScan(root / "scan7");
  ScanDatasetOptions options;
  options.scans = {root};  // a collection: scan7 before scan10
  options.views.num_views = 3;
  const ScanDataset dataset(options);
  ASSERT_EQ(dataset.size(), 8);
  EXPECT_EQ(dataset.Describe(0), "scan7 ref 0");
  EXPECT_EQ(dataset.Describe(7), "scan10 ref 3");
  const MvsSample s = dataset.Get(1);
  CheckSample(s);
  EXPECT_EQ(s.scan, "scan7");
  EXPECT_EQ(s.ref_view, 1);
  EXPECT_EQ(s.light, -1);
  EXPECT_EQ(s.src_views, (std::vector<int>{2, 3}));
  ASSERT_EQ(s.images.sizes(), (at::IntArrayRef{3, 3, 64, 96}));  // 100x70 -> 96x64 at (2, 3)
  const io::ScanLayout layout{root / "scan7"};
  const cv::Mat image = io::ReadImage(layout.ImagePath(2));
  for (int c = 0; c < 3; ++c) {
    EXPECT_FLOAT_EQ(s.images[1][c][10][20].item<float>(), image.at<cv::Vec3b>(13, 22)[c] / 255.0f);
  }
  EXPECT_FLOAT_EQ(s.intrinsics[0][0][2].item<float>(), 48.0f);  // 50 - 2
  EXPECT_FLOAT_EQ(s.intrinsics[0][1][2].item<float>(), 32.0f);  // 35 - 3
  EXPECT_FLOAT_EQ(s.intrinsics[0][0][0].item<float>(), 120.0f);
  ASSERT_TRUE(s.has_depth_gt());
  const cv::Mat depth = io::ReadPfm(layout.GtDepthPath(1));
  ASSERT_EQ(s.depth_gt.sizes(), (at::IntArrayRef{16, 24}));
  EXPECT_EQ(s.depth_gt[5][7].item<float>(), depth.at<float>(4 * 5 + 3, 4 * 7 + 2));
  EXPECT_TRUE(s.mask.equal((s.depth_gt > 0).to(at::kFloat)));
  EXPECT_FALSE(dataset.Get(3).has_depth_gt());  // view 3 has no GT file
  // Fit-range sampling uses the 4-number depth line.
  options.views.depth_sampling = DepthSampling::kFitRange;
  options.views.interval_scale = 1.0;
  options.views.num_depth = 16;
  const MvsSample fit = ScanDataset(options).Get(0);
  EXPECT_FLOAT_EQ(fit.depth_values[15].item<float>(), 500.0f);
}

TEST(ScanDataset, CropsPerViewAreSeededWindowsAtTheImagesScale) {
  const fs::path root = m3vs::testing::CreateTestDir();
  WriteScan(root / "scan1");
  ScanDatasetOptions options;
  options.scans = {root / "scan1"};
  options.views.resolution.crop_width = 64;
  options.views.resolution.crop_height = 32;
  options.crops_per_view = 3;
  const ScanDataset dataset(options);
  ASSERT_EQ(dataset.size(), 12);  // 4 references x 3 windows
  EXPECT_NE(dataset.DescribeData().find("scan1: 12 samples"), std::string::npos);
  const cv::Mat image = io::ReadImage(io::ScanLayout{root / "scan1"}.ImagePath(1));
  std::set<std::pair<float, float>> windows;
  for (int k = 0; k < 3; ++k) {
    const MvsSample s = dataset.Get(k + 3);  // reference 1, window k
    ASSERT_EQ(s.ref_view, 1);
    ASSERT_EQ(s.images.sizes(), (at::IntArrayRef{3, 3, 32, 64}));
    // No resize: K only shifts by the window's offset, and pixel (0, 0) is image (y0, x0).
    const float cx = s.intrinsics[0][0][2].item<float>(), cy = s.intrinsics[0][1][2].item<float>();
    EXPECT_FLOAT_EQ(s.intrinsics[0][0][0].item<float>(), 120.0f);
    const int x0 = static_cast<int>(std::lround(50.0f - cx)),
              y0 = static_cast<int>(std::lround(35.0f - cy));
    ASSERT_GE(x0, 0);
    ASSERT_LE(x0, 100 - 64);
    ASSERT_GE(y0, 0);
    ASSERT_LE(y0, 70 - 32);
    EXPECT_FLOAT_EQ(s.images[0][1][0][0].item<float>(), image.at<cv::Vec3b>(y0, x0)[1] / 255.0f);
    // Every view of the sample uses the same window.
    EXPECT_FLOAT_EQ(s.intrinsics[2][0][2].item<float>(), cx);
    windows.insert({cx, cy});
  }
  EXPECT_EQ(windows.size(), 3u);  // three different windows
  // The same seed gives the same samples; another seed other windows.
  EXPECT_TRUE(ScanDataset(options).Get(4).intrinsics.equal(dataset.Get(4).intrinsics));
  options.crop_seed = 2;
  EXPECT_FALSE(ScanDataset(options).Get(4).intrinsics.equal(dataset.Get(4).intrinsics));
}

TEST(ScanDataset, EmptyDepthRangeAndNoSourcesNameTheScanAndView) {
  const fs::path root = m3vs::testing::CreateTestDir();
  WriteScan(root / "scanA");
  const io::ScanLayout layout{root / "scanA"};
  io::MvsCamera cam = io::ReadMvsCamera(layout.CameraPath(2));
  cam.depth_max = cam.depth_min;  // empty range
  io::WriteMvsCamera(layout.CameraPath(2), cam);
  ScanDatasetOptions options;
  options.scans = {root / "scanA"};
  try {
    ScanDataset{options};
    FAIL() << "expected a DataError";
  } catch (const DataError& e) {
    EXPECT_NE(std::string(e.what()).find("scan scanA view 2 has an empty depth range"),
              std::string::npos)
        << e.what();
  }
  WriteScan(root / "scanB");
  io::PairFile lonely;
  for (int i = 0; i < 4; ++i) lonely.views.push_back({i, {}});
  io::WritePairFile(io::ScanLayout{root / "scanB"}.PairPath(), lonely);
  options.scans = {root / "scanB"};
  try {
    ScanDataset{options};
    FAIL() << "expected a DataError";
  } catch (const DataError& e) {
    EXPECT_NE(std::string(e.what()).find("scan scanB has no reference view with a source"),
              std::string::npos)
        << e.what();
  }
}

TEST(MixedDataset, WeightsSetEachPartsShareOfAnEpoch) {
  const fs::path root = m3vs::testing::CreateTestDir();
  WriteScan(root / "scan1");
  WriteScan(root / "scan2");
  ScanDatasetOptions a, b;
  a.scans = {root / "scan1"};
  b.scans = {root / "scan2"};
  b.views.resolution.crop_width = 64;
  b.crops_per_view = 2;  // 8 samples
  auto da = std::make_shared<ScanDataset>(a);
  auto db = std::make_shared<ScanDataset>(b);
  const MixedDataset mixed({{da, 0.25}, {db, 0.75}});
  ASSERT_EQ(mixed.size(), 12);  // 4 + 8 samples, shared 1 : 3
  EXPECT_EQ(mixed.CountOf(0), 3);
  EXPECT_EQ(mixed.CountOf(1), 9);
  EXPECT_EQ(mixed.Describe(0), "scan1 ref 0");
  EXPECT_EQ(mixed.Describe(3), "scan2 ref 0");
  EXPECT_EQ(mixed.Describe(11), "scan2 ref 0");  // the 9th of 8 samples cycles
  EXPECT_EQ(mixed.Get(5).scan, "scan2");
  EXPECT_THROW(MixedDataset({{da, 0.0}}), InvalidArgument);
  EXPECT_THROW(MixedDataset({}), InvalidArgument);
}

TEST(ScanDataset, DtuTestBottomCropAndErrors) {
  const fs::path root = m3vs::testing::CreateTestDir();
  WriteScan(root / "scan1");
  ScanDatasetOptions options;
  options.scans = {root / "scan1"};
  options.views.resolution.bottom_crop = 6;  // 70 -> 64 rows, K unchanged
  options.views.resolution.multiple = 4;
  const MvsSample s = ScanDataset(options).Get(0);
  ASSERT_EQ(s.images.sizes(), (at::IntArrayRef{3, 3, 64, 100}));
  EXPECT_FLOAT_EQ(s.intrinsics[0][1][2].item<float>(), 35.0f);
  fs::create_directories(root / "empty");
  options.scans = {root / "empty"};
  EXPECT_THROW(ScanDataset{options}, DataError);
  fs::remove(io::ScanLayout{root / "scan1"}.CameraPath(2));
  options.scans = {root / "scan1"};
  try {
    ScanDataset{options};
    FAIL() << "expected IoError";
  } catch (const IoError& e) {
    EXPECT_NE(std::string(e.what()).find("00000002_cam.txt"), std::string::npos) << e.what();
  }
}

TEST(ScanDataset, ReadsAColmapImport) {
  const fs::path root = m3vs::testing::CreateTestDir();
  const io::testing::SyntheticColmapScene scene = io::testing::MakeSyntheticColmapScene(4, 60);
  io::WriteColmapModel(root / "sparse", scene.model, io::ColmapFormat::kText);
  for (const auto& [id, im] : scene.model.images) {
    io::WriteImage(root / "images" / im.name, cv::Mat(240, 320, CV_8UC3, cv::Scalar(9, 9, 9)));
  }
  io::ColmapImportOptions import_options;
  import_options.progress = false;
  import_options.depth_num = 64;
  io::ImportColmap(root / "sparse", root / "images", root / "scan1", import_options);
  ScanDatasetOptions options;
  options.scans = {root / "scan1"};
  options.views.num_depth = 64;
  options.views.interval_scale = 1.0;
  const ScanDataset dataset(options);
  ASSERT_EQ(dataset.size(), 4);
  const MvsSample s = dataset.Get(0);
  ASSERT_EQ(s.images.sizes(), (at::IntArrayRef{3, 3, 224, 320}));  // 240 -> 224 rows at y0 = 8
  EXPECT_FLOAT_EQ(s.intrinsics[0][1][2].item<float>(), static_cast<float>(scene.cy - 8));
  // The hypotheses span the imported [depth_min, depth_max] of the reference.
  const io::MvsCamera cam = io::ReadMvsCamera(io::ScanLayout{root / "scan1"}.CameraPath(0));
  EXPECT_FLOAT_EQ(s.depth_values[0].item<float>(), static_cast<float>(cam.depth_min));
  EXPECT_NEAR(s.depth_values[63].item<float>(), *cam.depth_max, 1e-4 * *cam.depth_max);
}

TEST(BlendedMvsDataset, SkipsInvalidRangesAndFitsTheRange) {
  const fs::path root = m3vs::testing::CreateTestDir();
  const fs::path scene = root / "5a3ca9cb270f0e3f14d0eddb";
  io::WritePairFile(scene / "cams" / "pair.txt", MakePairs(3));
  for (int v = 0; v < 3; ++v) {
    io::MvsCamera cam = MakeCam(v, 80.0, 32.0, 32.0);
    cam.depth_min = v == 1 ? 0.0 : 2.0;  // view 1: invalid range, skipped as a reference
    cam.depth_interval = 0.01;
    cam.depth_num = 128;
    cam.depth_max = 6.0;
    char stem[16];
    std::snprintf(stem, sizeof(stem), "%08d", v);
    io::WriteMvsCamera(scene / "cams" / (std::string(stem) + "_cam.txt"), cam);
    io::WriteImage(scene / "blended_images" / (std::string(stem) + ".jpg"),
                   cv::Mat(64, 64, CV_8UC3, cv::Scalar(100, 100, 100)));
    io::WritePfm(scene / "rendered_depth_maps" / (std::string(stem) + ".pfm"),
                 cv::Mat(64, 64, CV_32FC1, cv::Scalar(3.0f)));
  }
  WriteStreamAtomically(root / "BlendedMVS_training.txt",
                        [&](std::ostream& out) { out << scene.filename().string() << "\n"; });
  BlendedMvsOptions options;
  options.root = root;
  const BlendedMvsDataset dataset(options);
  EXPECT_EQ(dataset.size(), 2);
  EXPECT_EQ(dataset.num_skipped(), 1);
  const MvsSample s = dataset.Get(1);
  EXPECT_EQ(s.ref_view, 2);
  EXPECT_EQ(s.src_views, (std::vector<int>{0, 1}));
  ASSERT_EQ(s.images.sizes(), (at::IntArrayRef{3, 3, 64, 64}));
  ASSERT_EQ(s.depth_values.size(0), 128);
  EXPECT_FLOAT_EQ(s.depth_values[0].item<float>(), 2.0f);
  EXPECT_FLOAT_EQ(s.depth_values[127].item<float>(), 6.0f);
  ASSERT_EQ(s.depth_gt.sizes(), (at::IntArrayRef{16, 16}));
  EXPECT_FLOAT_EQ(s.depth_gt.mean().item<float>(), 3.0f);
  EXPECT_NEAR(s.images.mean().item<float>(), 100.0f / 255.0f, 2.0f / 255.0f);  // JPEG
  options.masked_images = true;                                                // no *_masked.jpg
  EXPECT_THROW(BlendedMvsDataset(options).Get(0), IoError);
}

}  // namespace
}  // namespace m3vs::data
