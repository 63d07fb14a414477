// The depth map's own camera (FusionView::depth_camera, DEPTHS/cams/) against the scale guessed
// from the sizes (ComputeDepthScale), in memory and through LoadFusionInputs.
#include <gtest/gtest.h>
#include <opencv2/core.hpp>

#include <algorithm>
#include <cmath>
#include <filesystem>
#include <numeric>

#include "m3vs/fusion/depth_fusion.h"
#include "m3vs/fusion/fusion_io.h"
#include "m3vs/io/image.h"
#include "m3vs/io/layout.h"
#include "m3vs/io/mvsnet_cam.h"
#include "m3vs/io/pfm.h"
#include "m3vs/util/errors.h"

#include "tests/fixtures/fusion_test_scene.h"
#include "tests/testing.h"

namespace m3vs::fusion {
namespace {

using testing::AnalyticScene;

constexpr int kImageW = 256, kImageH = 192;

struct Scene {
  AnalyticScene geometry;
  std::vector<FusionView> views;
  io::PairFile pairs;
};

// Nine views of the analytic scene. cropped = false: 64x48 depth maps at K/4 (the guess is
// right). cropped = true: 48x36 depth maps of the centre of the K/4 grid (K/4 shifted by (8, 6)),
// whose sizes suggest a 0.1875 scale without a crop, which is wrong. With depth_cameras every view
// carries its true depth-map camera.
Scene MakeScene(bool cropped, bool depth_cameras) {
  Scene s;
  const auto cams = testing::CapCameras(3, 3, 5.0, 0.25, 300.0, 128.0, 96.0);
  for (size_t i = 0; i < cams.size(); ++i) {
    io::MvsCamera depth_cam = cams[i].Scaled(0.25, 0.25);
    if (cropped) depth_cam = depth_cam.Cropped(8, 6);
    const cv::Size depth_size = cropped ? cv::Size(48, 36) : cv::Size(64, 48);
    FusionView v = testing::RenderViewWithDepthK(s.geometry,
                                                 cams[i],
                                                 depth_cam.K,
                                                 static_cast<int>(i),
                                                 {kImageW, kImageH},
                                                 depth_size,
                                                 /*with_normals=*/true,
                                                 /*with_image=*/true);
    if (depth_cameras) v.depth_camera = depth_cam;
    s.views.push_back(v);
  }
  s.pairs = testing::NearestPairs(cams, 4);
  return s;
}

using testing::QuietOptions;

double MeanSurfaceDistance(const io::PointCloud& cloud, const AnalyticScene& scene) {
  double sum = 0;
  for (const auto& p : cloud.points) sum += scene.Distance(p.cast<double>());
  return cloud.size() ? sum / cloud.size() : 0.0;
}

int64_t ValidPixels(const FusionResult& r) {
  int64_t n = 0;
  for (const auto& s : r.stats) n += s.valid;
  return n;
}

void ExpectSameCloud(const io::PointCloud& a, const io::PointCloud& b) {
  ASSERT_EQ(a.size(), b.size());
  ASSERT_EQ(a.colors.size(), b.colors.size());
  ASSERT_EQ(a.normals.size(), b.normals.size());
  for (size_t i = 0; i < a.size(); ++i) {
    ASSERT_EQ(a.points[i], b.points[i]) << i;
    if (!a.colors.empty()) ASSERT_EQ(a.colors[i], b.colors[i]) << i;
    if (!a.normals.empty()) ASSERT_EQ(a.normals[i], b.normals[i]) << i;
  }
}

TEST(DepthCamera, EqualToTheGuessGivesTheSameCloudBitForBit) {
  const Scene guessed = MakeScene(false, false), own = MakeScene(false, true);
  const FusionResult a = FuseDepthMaps(guessed.views, guessed.pairs, QuietOptions());
  const FusionResult b = FuseDepthMaps(own.views, own.pairs, QuietOptions());
  ASSERT_GT(a.cloud.size(), 1000u);
  ExpectSameCloud(a.cloud, b.cloud);
}

TEST(DepthCamera, ACroppedDepthMapNeedsItsOwnCamera) {
  const Scene own = MakeScene(true, true), guessed = MakeScene(true, false);
  const FusionResult r = FuseDepthMaps(own.views, own.pairs, QuietOptions());
  // With its camera: on the surface, and complete where the views overlap.
  ASSERT_GT(r.cloud.size(), 0u);
  EXPECT_LT(MeanSurfaceDistance(r.cloud, own.geometry), 2e-3);
  EXPECT_GT(static_cast<double>(r.cloud.size()) / ValidPixels(r), 0.45);  // smaller overlaps
  // Colours: the image pixel that the depth camera maps each point's depth pixel to, i.e. the
  // projection of the point into the image camera (R = x mod 256, G = y mod 256).
  const io::MvsCamera& cam = own.views[own.pairs.views[0].ref_id].camera;
  const int64_t first_view_points = r.stats[0].fused;
  ASSERT_GT(first_view_points, 100);
  for (int64_t i = 0; i < first_view_points; ++i) {
    const Eigen::Vector4d x(
        r.cloud.points[i].x(), r.cloud.points[i].y(), r.cloud.points[i].z(), 1.0);
    const Eigen::Vector3d q = cam.K * (cam.cam_from_world * x).head<3>();
    ASSERT_EQ(int{r.cloud.colors[i][0]}, std::lround(q.x() / q.z()) % 256) << i;
    ASSERT_EQ(int{r.cloud.colors[i][1]}, std::lround(q.y() / q.z()) % 256) << i;
  }
  // Guessed from the sizes: the wrong scale leaves few points, and those off the surface.
  const FusionResult g = FuseDepthMaps(guessed.views, guessed.pairs, QuietOptions());
  // Measured: 1006 points (a quarter of 8234 is 2058) at 0.031 mean distance (34x that with
  // the camera).
  EXPECT_LT(g.cloud.size() * 4, r.cloud.size());
  EXPECT_GT(MeanSurfaceDistance(g.cloud, guessed.geometry),
            10 * MeanSurfaceDistance(r.cloud, own.geometry));
}

TEST(DepthCamera, AnotherExtrinsicIsADataError) {
  Scene s = MakeScene(false, true);
  s.views[2].depth_camera->cam_from_world(0, 3) += 0.5;
  EXPECT_THROW(FuseDepthMaps(s.views, s.pairs, QuietOptions()), DataError);
}

// Writes the scene in the scan + DEPTHS layouts (DEPTHS/cams/ when the views have cameras).
void WriteScene(const Scene& s, const std::filesystem::path& scan, const io::DepthsLayout& out) {
  io::WritePairFile(io::ScanLayout{scan}.PairPath(), s.pairs);
  for (const FusionView& v : s.views) {
    io::WriteMvsCamera(io::ScanLayout{scan}.CameraPath(v.id), v.camera);
    io::WriteImage(scan / "images" / (io::ViewFileStem(v.id) + ".png"), v.image);
    io::WritePfm(out.DepthPath(v.id), v.depth);
    io::WritePfm(out.ConfidencePath(v.id), v.confidence);
    io::WritePfm(out.NormalPath(v.id), v.normal);
    if (v.depth_camera) io::WriteMvsCamera(out.CameraPath(v.id), *v.depth_camera);
  }
}

FusionLoadOptions QuietLoad() {
  FusionLoadOptions lo;
  lo.show_progress = false;
  return lo;
}

TEST(DepthCamera, LoadsDepthsCamsAndFusesTheCroppedMapsRight) {
  const Scene s = MakeScene(true, true);
  const auto dir = m3vs::testing::CreateTestDir();
  const io::DepthsLayout out{dir / "depths"};
  WriteScene(s, dir / "scan", out);
  ::testing::internal::CaptureStderr();
  const FusionInputs in = LoadFusionInputs(dir / "scan", out.root, QuietLoad());
  const std::string log = ::testing::internal::GetCapturedStderr();
  EXPECT_EQ(log.find("cams/"), std::string::npos) << log;
  EXPECT_TRUE(in.has_depth_cameras);
  for (const FusionView& v : in.views) {
    ASSERT_TRUE(v.depth_camera.has_value());
    EXPECT_EQ(v.depth_camera->K, s.views[v.id].depth_camera->K);  // cam.txt round-trips doubles
  }
  ExpectSameCloud(FuseDepthMaps(in.views, in.pairs, QuietOptions()).cloud,
                  FuseDepthMaps(s.views, s.pairs, QuietOptions()).cloud);

  // A missing camera inside cams/ and a camera of another view are DataErrors.
  io::WriteMvsCamera(out.CameraPath(3), *s.views[4].depth_camera);
  EXPECT_THROW(LoadFusionInputs(dir / "scan", out.root, QuietLoad()), DataError);
  std::filesystem::remove(out.CameraPath(3));
  EXPECT_THROW(LoadFusionInputs(dir / "scan", out.root, QuietLoad()), DataError);
}

TEST(DepthCamera, AnOldFolderWithoutCamsWarnsOnceAndGuesses) {
  const Scene s = MakeScene(false, false);
  const auto dir = m3vs::testing::CreateTestDir();
  const io::DepthsLayout out{dir / "depths"};
  WriteScene(s, dir / "scan", out);
  ::testing::internal::CaptureStderr();
  const FusionInputs in = LoadFusionInputs(dir / "scan", out.root, QuietLoad());
  const std::string log = ::testing::internal::GetCapturedStderr();
  EXPECT_FALSE(in.has_depth_cameras);
  const std::string warning = "no cams/ folder in " + out.root.string();
  const size_t at = log.find(warning);
  ASSERT_NE(at, std::string::npos) << log;
  EXPECT_EQ(log.find("cams/", at + warning.size()), std::string::npos) << "warned twice: " << log;
  for (const FusionView& v : in.views) EXPECT_FALSE(v.depth_camera.has_value());
  ExpectSameCloud(FuseDepthMaps(in.views, in.pairs, QuietOptions()).cloud,
                  FuseDepthMaps(s.views, s.pairs, QuietOptions()).cloud);

  // DEPTHS inside the scan folder: its cams/ are the scan's (full-resolution K), never taken for
  // the depth maps' cameras.
  WriteScene(s, dir / "scan", io::DepthsLayout{dir / "scan"});
  ::testing::internal::CaptureStderr();
  const FusionInputs inside = LoadFusionInputs(dir / "scan", dir / "scan", QuietLoad());
  EXPECT_NE(::testing::internal::GetCapturedStderr().find("is the scan folder"), std::string::npos);
  EXPECT_FALSE(inside.has_depth_cameras);
  ExpectSameCloud(FuseDepthMaps(inside.views, inside.pairs, QuietOptions()).cloud,
                  FuseDepthMaps(s.views, s.pairs, QuietOptions()).cloud);
}

}  // namespace
}  // namespace m3vs::fusion
