// Dataset-level tests: the GT is self-consistent across views, the layouts are complete, and the
// output is a deterministic function of the seed.
#include <gtest/gtest.h>
#include <opencv2/core.hpp>

#include <Eigen/Geometry>
#include <algorithm>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <iterator>
#include <map>
#include <string>

#include "m3vs/io/image.h"
#include "m3vs/io/layout.h"
#include "m3vs/io/mat_file.h"
#include "m3vs/io/mvsnet_cam.h"
#include "m3vs/io/pfm.h"
#include "m3vs/io/ply.h"
#include "m3vs/synth/synthesize.h"
#include "m3vs/util/errors.h"
#include "m3vs/util/file_utils.h"

#include "tests/testing.h"

namespace m3vs::synth {
namespace {
namespace fs = std::filesystem;

SynthOptions SmallOptions() {
  SynthOptions o;
  o.layout = SynthLayout::kBoth;
  o.num_scans = 2;
  o.val_scans = 0;
  o.test_scans = 1;
  o.rig.num_views = 4;
  o.width = 96;
  o.height = 72;
  o.train_width = 64;
  o.train_height = 48;
  o.gt_spacing = 3.0;
  o.score_spacing = 8.0;
  o.obs_mask.resolution = 4.0;
  o.progress = false;
  return o;
}

// Every regular file under `root`, by relative path, with its bytes.
std::map<std::string, std::string> ReadTree(const fs::path& root) {
  std::map<std::string, std::string> files;
  for (const auto& entry : fs::recursive_directory_iterator(root)) {
    if (entry.is_regular_file()) {
      files[fs::relative(entry.path(), root).string()] = ReadFileToString(entry.path());
    }
  }
  return files;
}

// Inverse depth interpolated bilinearly (exact on planes for a pinhole camera).
double InterpolateDepth(const cv::Mat& depth, double u, double v) {
  const int x = static_cast<int>(std::floor(u)), y = static_cast<int>(std::floor(v));
  const double a = u - x, b = v - y;
  auto inv = [&](int yy, int xx) { return 1.0 / depth.at<float>(yy, xx); };
  const double w = (1 - a) * (1 - b) * inv(y, x) + a * (1 - b) * inv(y, x + 1) +
                   (1 - a) * b * inv(y + 1, x) + a * b * inv(y + 1, x + 1);
  return 1.0 / w;
}

TEST(Synth, GtDepthIsConsistentAcrossViews) {
  SynthOptions o;
  o.rig.num_views = 12;
  o.width = 320;
  o.height = 240;
  const std::vector<io::MvsCamera> cams = ScanCameras(o);
  const Scene scene = ScanScene(o, 1);
  // The other views' GT depth is rendered 4x finer (the same cameras, K x 4) so that
  // interpolating it between pixel centres is accurate to ~1e-4 on the curved surfaces too
  // (at 320x240 a sphere of 20 mm radius bends by ~0.2% between pixels).
  const io::MvsCamera A = cams[0];
  const cv::Size size_a = o.ScanImageSize(), size_b(4 * o.width, 4 * o.height);
  const DepthRender depth_a = RenderDepth(scene, A, size_a, o.ValidDepthRange());
  int checked = 0, occluded = 0, grazing = 0;
  double max_rel = 0;
  for (int b : {1, 4, 11}) {
    const io::MvsCamera B = cams[b].Scaled(4, 4);
    const DepthRender depth_b = RenderDepth(scene, B, size_b, o.ValidDepthRange());
    for (int y = 0; y < size_a.height; y += 2) {
      for (int x = 0; x < size_a.width; x += 2) {
        const float z = depth_a.depth.at<float>(y, x);
        if (z <= 0) continue;
        const Eigen::Vector3d X = A.Center() + static_cast<double>(z) * RayDirection(A, x, y);
        double u, v, zb;
        if (!Project(B, X, &u, &v, &zb)) continue;
        if (u < 0 || v < 0 || u >= size_b.width - 1 || v >= size_b.height - 1) continue;
        // Visible in B: nothing on the segment from B's centre to X.
        if (scene.Occluded(B.Center(), X - B.Center(), 1.0 - 1e-6)) {
          ++occluded;
          continue;
        }
        // The four neighbours in B must see the same face (no depth discontinuity).
        const int surface = depth_a.surface.at<int32_t>(y, x);
        const int bx = static_cast<int>(std::floor(u)), by = static_cast<int>(std::floor(v));
        bool same = true;
        for (int dy = 0; dy < 2; ++dy) {
          for (int dx = 0; dx < 2; ++dx) {
            same = same && depth_b.surface.at<int32_t>(by + dy, bx + dx) == surface;
          }
        }
        if (!same) continue;
        // Skip grazing views (over 75 degrees from the normal): there the depth along the image
        // has a square-root singularity at the silhouette that no interpolation follows.
        const Hit hit = scene.Intersect(A.Center(), RayDirection(A, x, y));
        const Eigen::Vector3d ray_b = (X - B.Center()).normalized();
        if (std::abs(ray_b.dot(hit.normal)) < std::cos(75.0 * M_PI / 180.0)) {
          ++grazing;
          continue;
        }
        const double rel = std::abs(InterpolateDepth(depth_b.depth, u, v) - zb) / zb;
        max_rel = std::max(max_rel, rel);
        EXPECT_LT(rel, 1e-3) << "view 0 pixel (" << x << ", " << y << ") in view " << b << ": "
                             << scene.primitives[surface / kFacesPerPrimitive].ToString()
                             << " face " << surface % kFacesPerPrimitive;
        ++checked;
      }
    }
  }
  EXPECT_GT(checked, 10000);
  EXPECT_GT(occluded, 50);  // the test does meet occlusions
  EXPECT_LT(grazing, checked / 10);
  RecordProperty("max_relative_error", std::to_string(max_rel));
  std::printf("checked %d, occluded %d, grazing %d, max relative error %.2e\n",
              checked,
              occluded,
              grazing,
              max_rel);
}

TEST(Synth, LayoutsAreCompleteWithTheRightSizes) {
  const fs::path dir = testing::CreateTestDir();
  const SynthOptions o = SmallOptions();
  const SynthResult result = Synthesize(o, dir);
  ASSERT_EQ(result.scans.size(), 2u);
  ASSERT_EQ(result.scan_roots.size(), 2u);
  EXPECT_EQ(io::DetectLayout(result.training_root), io::LayoutKind::kTraining);
  EXPECT_EQ(io::DetectLayout(dir / "dtu_testing"), io::LayoutKind::kScanCollection);

  const io::TrainingLayout train{result.training_root};
  const io::PairFile train_pairs = io::ReadPairFile(train.PairPath());
  ASSERT_EQ(train_pairs.views.size(), 4u);
  for (const io::ViewPair& p : train_pairs.views) EXPECT_EQ(p.sources.size(), 3u);
  const std::vector<io::MvsCamera> image_cams = TrainingImageCameras(o);
  for (int v = 0; v < 4; ++v) {
    const io::MvsCamera cam = io::ReadMvsCamera(train.CameraPath(v));
    const io::MvsCamera depth_cam = image_cams[v].Scaled(0.25, 0.25);
    EXPECT_NEAR((cam.K - depth_cam.K).norm(), 0.0, 1e-4);
    EXPECT_NEAR((cam.cam_from_world - depth_cam.cam_from_world).norm(), 0.0, 1e-4);
    EXPECT_DOUBLE_EQ(cam.depth_min, 425.0);
    EXPECT_DOUBLE_EQ(cam.depth_interval, 2.5);
    const io::MvsCamera full =
        io::ReadMvsCamera(train.PairPath().parent_path() / cv::format("%08d_cam.txt", v));
    EXPECT_NEAR(full.K(0, 0), kDtuFx, 1e-3);
    for (const std::string scan : {"scan1", "scan2"}) {
      for (int light = 0; light < 7; ++light) {
        EXPECT_EQ(io::ReadImageSize(train.ImagePath(scan, v, light)), cv::Size(64, 48));
      }
      EXPECT_EQ(io::ReadPfm(train.DepthPath(scan, v)).size(), cv::Size(16, 12));
      const cv::Mat mask = io::ReadImage(train.DepthMaskPath(scan, v), io::ImageColor::kGray);
      EXPECT_EQ(mask.size(), cv::Size(16, 12));
      EXPECT_GT(cv::countNonZero(mask), 0);
    }
  }
  EXPECT_EQ(ReadFileToString(train.ListPath("train")), "scan1\n");
  EXPECT_EQ(ReadFileToString(train.ListPath("val")), "");
  EXPECT_EQ(ReadFileToString(train.ListPath("test")), "scan2\n");

  for (const fs::path& root : result.scan_roots) {
    const io::ScanLayout scan{root};
    EXPECT_EQ(io::DetectLayout(root), io::LayoutKind::kScan);
    EXPECT_EQ(io::ReadPairFile(scan.PairPath()).views.size(), 4u);
    const Scene scene = ScanScene(o, root.filename() == "scan1" ? 1 : 2);
    const std::vector<io::MvsCamera> cams = ScanCameras(o);
    for (int v = 0; v < 4; ++v) {
      EXPECT_EQ(scan.ImagePath(v).extension(), ".jpg");
      EXPECT_EQ(io::ReadImageSize(scan.ImagePath(v)), cv::Size(96, 72));
      const io::MvsCamera cam = io::ReadMvsCamera(scan.CameraPath(v));
      EXPECT_NEAR((cam.K - DtuIntrinsics(96, 72)).norm(), 0.0, 1e-4);
      // The PFM holds exactly the rendered GT depth.
      const cv::Mat depth = io::ReadPfm(scan.GtDepthPath(v));
      const DepthRender expected =
          RenderDepth(scene, cams[v], o.ScanImageSize(), o.ValidDepthRange());
      EXPECT_EQ(cv::norm(depth, expected.depth, cv::NORM_INF), 0.0);
    }
    // GT points: on the analytic object surfaces, above the plane, inside the ObsMask.
    const io::PointCloud cloud = io::ReadPly(scan.GtPointsPath());
    ASSERT_GT(cloud.size(), 1000u);
    const io::ObsMask mask = io::ReadObsMask(scan.ObsMaskPath());
    const Eigen::Vector4d plane = io::ReadPlane(scan.PlanePath());
    EXPECT_NEAR((plane - Eigen::Vector4d(0, 0, 1, 0)).norm(), 0.0, 1e-12);
    for (const Eigen::Vector3f& pf : cloud.points) {
      const Eigen::Vector3d p = pf.cast<double>();
      double best = 1e30;
      for (const Primitive& prim : scene.primitives) {
        if (prim.IsObject()) best = std::min(best, std::abs(prim.SignedDistance(p)));
      }
      ASSERT_LT(best, 1e-3) << p.transpose();
      ASSERT_GT(plane.dot(p.homogeneous()), 0.0);
      int64_t idx[3];
      for (int k = 0; k < 3; ++k) idx[k] = std::lround((p[k] - mask.bb_min[k]) / mask.resolution);
      ASSERT_TRUE(mask.At(idx[0], idx[1], idx[2])) << p.transpose();
    }
  }
}

TEST(Synth, SameSeedSameBytesDifferentSeedDifferent) {
  const fs::path dir = testing::CreateTestDir();
  SynthOptions o = SmallOptions();
  o.num_scans = 1;
  o.test_scans = 0;
  o.rig.num_views = 3;
  Synthesize(o, dir / "a");
  o.threads = 1;  // determinism does not depend on the thread count
  Synthesize(o, dir / "b");
  o.seed = 2;
  Synthesize(o, dir / "c");
  const auto a = ReadTree(dir / "a"), b = ReadTree(dir / "b"), c = ReadTree(dir / "c");
  ASSERT_GT(a.size(), 30u);
  ASSERT_EQ(a.size(), b.size());
  for (const auto& [name, bytes] : a) {
    ASSERT_TRUE(b.count(name)) << name;
    EXPECT_TRUE(bytes == b.at(name)) << name << " differs between two runs with the same seed";
  }
  int differing = 0;
  for (const auto& [name, bytes] : a) differing += c.count(name) && c.at(name) != bytes;
  EXPECT_GT(differing, 20);
  EXPECT_NE(a.at("dtu_testing/scan1/images/00000000.jpg"),
            c.at("dtu_testing/scan1/images/00000000.jpg"));
}

TEST(Synth, OptionsAreChecked) {
  SynthOptions o;
  EXPECT_NO_THROW(o.Check());
  EXPECT_NE(o.ToString().find("layout=both"), std::string::npos);
  o.train_width = 642;
  EXPECT_THROW(o.Check(), InvalidArgument);
  o = SynthOptions();
  o.num_scans = 2;
  o.val_scans = 1;
  o.test_scans = 1;
  EXPECT_THROW(o.Check(), InvalidArgument);
  o = SynthOptions();
  o.render.supersampling = 0;
  EXPECT_THROW(o.Check(), InvalidArgument);
  o = SynthOptions();
  o.num_scans = 10;
  std::vector<std::string> train, val, test;
  o.Splits(&train, &val, &test);
  EXPECT_EQ(train.size(), 6u);
  EXPECT_EQ(val.size(), 2u);
  EXPECT_EQ(test, (std::vector<std::string>{"scan9", "scan10"}));
  EXPECT_NEAR(o.ValidDepthRange().max, 931.15, 1e-9);
}

}  // namespace
}  // namespace m3vs::synth
