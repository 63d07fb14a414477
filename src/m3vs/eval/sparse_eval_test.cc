#include "m3vs/eval/sparse_eval.h"

#include <gtest/gtest.h>
#include <nlohmann/json.hpp>
#include <opencv2/core.hpp>

#include <cmath>
#include <filesystem>
#include <fstream>

#include "m3vs/io/image.h"
#include "m3vs/io/layout.h"
#include "m3vs/io/mvsnet_cam.h"
#include "m3vs/io/pfm.h"
#include "m3vs/util/errors.h"

#include "tests/fixtures/colmap_test_scene.h"
#include "tests/testing.h"

namespace m3vs::eval {
namespace {

namespace fs = std::filesystem;

// Two views of 64x48 (K: f = 50, c = (32, 24)); view 0 has 16x12 depth maps: depth 10 (0 in
// the block around depth pixel (5, 5)), confidence 0.9 on the left half and 0.3 on the right.
struct Scene {
  fs::path scan, depths;
};

Scene MakeScene() {
  Scene s;
  const fs::path root = m3vs::testing::CreateTestDir();
  s.scan = root / "scan";
  s.depths = root / "depths";
  const io::ScanLayout layout{s.scan};
  for (int v = 0; v < 2; ++v) {
    io::MvsCamera cam;
    cam.K << 50, 0, 32, 0, 50, 24, 0, 0, 1;
    cam.cam_from_world(0, 3) = -1.0 * v;
    cam.depth_min = 5;
    cam.depth_interval = 0.1;
    io::WriteMvsCamera(layout.CameraPath(v), cam);
    io::WriteImage(s.scan / "images" / (io::ViewFileStem(v) + ".png"),
                   cv::Mat(48, 64, CV_8UC3, cv::Scalar(90, 90, 90)));
  }
  cv::Mat depth(12, 16, CV_32FC1, cv::Scalar(10.0f)), conf(12, 16, CV_32FC1, cv::Scalar(0.9f));
  depth(cv::Rect(4, 4, 3, 3)) = 0.0f;
  conf(cv::Rect(8, 0, 8, 12)) = 0.3f;
  io::WritePfm(s.depths / "depth_est" / "00000000.pfm", depth);
  io::WritePfm(s.depths / "confidence" / "00000000.pfm", conf);
  return s;
}

void WriteText(const fs::path& path, const std::string& text) { std::ofstream(path) << text; }

TEST(SparseEval, CoverageErrorsAndRejectsPerConfidence) {
  const Scene s = MakeScene();
  const fs::path points = s.scan / "sparse_gt.txt";
  WriteText(points,
            "# view u v depth\n"
            "0 4 4 10.0\n"     // depth pixel (1, 1): 10, conf 0.9 -> exact
            "0 40 8 10.2\n"    // (10, 2): 10, conf 0.3 -> 1.96 %, 2 intervals
            "0 20 20 9.0\n"    // (5, 5): no depth
            "0 70 10 9.0\n"    // outside the 64-wide image
            "7 10 10 9.0\n"    // no view 7
            "1 10 10 9.0\n");  // view 1 has no depth map
  const SparsePoints sparse = SparseFromFile(points, ReadScanCams(s.scan));
  ASSERT_EQ(sparse.observations.size(), 6u);
  ASSERT_EQ(sparse.points.size(), 5u);  // one per observation of a known view
  // Back-projection: view 0 pixel (4, 4) at z = 10 -> x = (4 - 32) / 50 * 10.
  EXPECT_NEAR(sparse.points[0].x(), -5.6f, 1e-5);
  SparseEvalOptions o;
  const SparseEvalResult r = EvaluateSparse(sparse, s.scan, s.depths, nullptr, o);
  EXPECT_EQ(r.observations, 6);
  EXPECT_EQ(r.evaluated, 3);
  EXPECT_EQ(r.rejects.outside_image, 1);
  EXPECT_EQ(r.rejects.unknown_view, 1);
  EXPECT_EQ(r.rejects.no_depth_map, 1);
  EXPECT_NE(r.rejects.first_problem.find("sparse_gt.txt:5"), std::string::npos)
      << r.rejects.first_problem;
  ASSERT_EQ(r.depth.size(), 3u);  // conf > 0, 0.5, 0.8
  const SparseDepthRow& all = r.depth[0];
  EXPECT_EQ(all.covered, 2);
  EXPECT_NEAR(all.coverage, 2.0 / 3, 1e-12);
  EXPECT_NEAR(all.median_rel, 0.5 * (0.2 / 10.2), 1e-6);
  ASSERT_EQ(all.within_pct.size(), 4u);
  EXPECT_DOUBLE_EQ(all.within_pct[0], 0.5);  // <= 0.5 %: the exact one
  EXPECT_DOUBLE_EQ(all.within_pct[2], 1.0);  // <= 2 %
  EXPECT_DOUBLE_EQ(all.within_int[0], 0.5);  // <= 1 interval
  EXPECT_DOUBLE_EQ(all.within_int[1], 1.0);  // <= 2 intervals
  const SparseDepthRow& half = r.depth[1];
  EXPECT_EQ(half.covered, 1);
  EXPECT_NEAR(half.coverage, 1.0 / 3, 1e-12);
  EXPECT_DOUBLE_EQ(half.median_rel, 0.0);
  EXPECT_EQ(r.depth[2].covered, 1);  // 0.9 > 0.8
  EXPECT_FALSE(r.fused.has_value());
  // With fusion masks: only the kept pixel (1, 1) counts for the fused depths.
  cv::Mat kept(12, 16, CV_8UC1, cv::Scalar(0));
  kept.at<uint8_t>(1, 1) = 255;
  io::WriteImage(s.depths / "masks" / "00000000_final.png", kept);
  o.fusion_masks = s.depths / "masks";
  const SparseEvalResult f = EvaluateSparse(sparse, s.scan, s.depths, nullptr, o);
  ASSERT_TRUE(f.fused.has_value());
  EXPECT_EQ(f.fused->covered, 1);
  EXPECT_NEAR(f.fused->coverage, 1.0 / 3, 1e-12);
  EXPECT_DOUBLE_EQ(f.fused->median_rel, 0.0);
  const nlohmann::json j = ToJson(f);
  EXPECT_EQ(j["fused"]["kept"], 1);
  EXPECT_EQ(j["rejected"]["outside_image"], 1);
  EXPECT_EQ(j["depth"][1]["covered"], 1);
}

// View 0's depth map as m3vs infer writes it for a dataset that centre-crops the 64x48 image to
// 48x32 (offset (8, 8)) and predicts at 1/4: 12x8, depth(y, x) = 20 + x + 12 y, with its camera
// (the scan cam cropped, then K / 4) in DEPTHS/cams/.
Scene MakeCroppedScene() {
  Scene s = MakeScene();
  fs::remove_all(s.depths);
  cv::Mat depth(8, 12, CV_32FC1);
  for (int y = 0; y < 8; ++y) {
    for (int x = 0; x < 12; ++x) depth.at<float>(y, x) = static_cast<float>(20 + x + 12 * y);
  }
  const io::DepthsLayout layout{s.depths};
  io::WritePfm(layout.DepthPath(0), depth);
  const io::MvsCamera scan_cam = io::ReadMvsCamera(io::ScanLayout{s.scan}.CameraPath(0));
  io::WriteMvsCamera(layout.CameraPath(0), scan_cam.Cropped(8, 8).Scaled(0.25, 0.25));
  return s;
}

TEST(SparseEval, CroppedDepthMapsAreReadThroughTheirCamera) {
  const Scene s = MakeCroppedScene();
  const fs::path points = s.scan / "sparse_gt.txt";
  // Image pixel (u, v) is depth pixel (u / 4 - 2, v / 4 - 2); the depths are the map's there.
  WriteText(points,
            "0 20 16 47\n"   // depth pixel (3, 2)
            "0 40 28 88\n"   // (8, 5)
            "0 52 36 115\n"  // (11, 7)
            "0 2 24 30\n");  // (-1.5, 4): cropped away
  const SparsePoints sparse = SparseFromFile(points, ReadScanCams(s.scan));
  ::testing::internal::CaptureStderr();
  const SparseEvalResult r = EvaluateSparse(sparse, s.scan, s.depths, nullptr, {});
  const std::string log = ::testing::internal::GetCapturedStderr();
  EXPECT_EQ(log.find("no cams/"), std::string::npos) << log;
  EXPECT_EQ(r.evaluated, 3);
  EXPECT_EQ(r.rejects.outside_depth_map, 1);
  EXPECT_NE(r.rejects.first_problem.find("sparse_gt.txt:4"), std::string::npos)
      << r.rejects.first_problem;
  EXPECT_EQ(r.depth[0].covered, 3);
  EXPECT_EQ(r.depth[0].median_rel, 0.0);
  EXPECT_EQ(r.depth[0].within_pct[0], 1.0);
  EXPECT_EQ(ToJson(r)["rejected"]["outside_depth_map"], 1);

  // The camera of another view (another extrinsic) is a DataError, as is a missing one.
  const io::DepthsLayout layout{s.depths};
  io::MvsCamera other = io::ReadMvsCamera(layout.CameraPath(0));
  other.cam_from_world(0, 3) = -1.0;
  io::WriteMvsCamera(layout.CameraPath(0), other);
  EXPECT_THROW(EvaluateSparse(sparse, s.scan, s.depths, nullptr, {}), DataError);
  fs::remove(layout.CameraPath(0));
  EXPECT_THROW(EvaluateSparse(sparse, s.scan, s.depths, nullptr, {}), DataError);

  // An old folder without cams/: one warning, and the scale guessed from the sizes (12 / 64,
  // 8 / 48), which misplaces three of the four observations on the cropped map.
  fs::remove_all(layout.CameraDir());
  ::testing::internal::CaptureStderr();
  const SparseEvalResult guessed = EvaluateSparse(sparse, s.scan, s.depths, nullptr, {});
  const std::string old_log = ::testing::internal::GetCapturedStderr();
  const std::string warning = "no cams/ folder in " + s.depths.string();
  const size_t at = old_log.find(warning);
  ASSERT_NE(at, std::string::npos) << old_log;
  EXPECT_EQ(old_log.find("cams/", at + warning.size()), std::string::npos) << old_log;
  EXPECT_EQ(guessed.evaluated, 4);
  EXPECT_EQ(guessed.rejects.outside_depth_map, 0);
  // (20, 16) -> depth pixel (lround(3.75), lround(2.67)) = (4, 3): 60, not 47.
  EXPECT_GT(guessed.depth[0].median_rel, 0.1);
}

TEST(SparseEval, TracksAverageAndCloudWithinTau) {
  const Scene s = MakeScene();
  const fs::path tracks = s.scan / "sparse_gt_tracks.txt";
  // Point 3 seen by both views at the same world point (0, 0, 10): view 1 is shifted by x - 1.
  EXPECT_FALSE(LoadSparsePoints(s.scan).has_value());  // no sparse file yet
  WriteText(tracks, "3 0 32 24 10\n3 1 27 24 10\n8 0 4 4 10\n");
  WriteText(s.scan / "sparse_gt.txt", "0 32 24 10\n");
  const SparsePoints sparse = *LoadSparsePoints(s.scan);  // the tracks file comes first
  ASSERT_EQ(sparse.points.size(), 2u);
  EXPECT_EQ(LoadSparsePoints(s.scan, s.scan / "sparse_gt.txt")->points.size(), 1u);
  EXPECT_NEAR((sparse.points[0] - Eigen::Vector3f(0, 0, 10)).norm(), 0.0f, 1e-5);
  // Median depth 10: tau = 0.05 and 0.1. The cloud has a point 0.07 from point 3 only.
  std::vector<Eigen::Vector3f> cloud = {Eigen::Vector3f(0.07f, 0, 10), Eigen::Vector3f(50, 0, 0)};
  const SparseEvalResult r = EvaluateSparse(sparse, s.scan, fs::path(), &cloud, {});
  EXPECT_TRUE(r.depth.empty());
  EXPECT_EQ(r.cloud_points, 2);
  ASSERT_EQ(r.tau.size(), 2u);
  EXPECT_NEAR(r.tau[0], 0.05, 1e-12);
  EXPECT_DOUBLE_EQ(r.within_tau[0], 0.0);
  EXPECT_DOUBLE_EQ(r.within_tau[1], 0.5);
}

TEST(SparseEval, ColmapObservationsUseTheImageIdMap) {
  const auto scene = io::testing::MakeSyntheticColmapScene(3, 20);
  const fs::path root = m3vs::testing::CreateTestDir();
  const fs::path model = root / "sparse";
  io::WriteColmapModel(model, scene.model, io::ColmapFormat::kBinary);
  const fs::path scan = root / "scan";
  fs::create_directories(scan);
  // Scan view k = the k-th image by ascending id, written the way import-colmap does.
  std::ofstream ids(scan / "image_ids.txt");
  for (size_t k = 0; k < scene.image_ids.size(); ++k) {
    ids << k << " " << scene.image_ids[k] << " img" << k << ".png\n";
  }
  ids.close();
  const SparsePoints sparse = SparseFromColmap(model, scan);
  EXPECT_EQ(sparse.points.size(), 20u);
  EXPECT_EQ(sparse.observations.size(), 60u);  // every point in every image
  // Each observation's depth is z in its image's camera.
  const auto& o = sparse.observations.front();
  const io::ColmapImage& img = scene.model.images.at(scene.image_ids[o.view]);
  const Eigen::Vector4d x = img.CamFromWorld() * scene.model.points3d.at(o.point).xyz.homogeneous();
  EXPECT_NEAR(o.depth, x.z(), 1e-9);
  // COLMAP's xy is taken as stored (import-colmap copies K unchanged, so the cams agree with
  // it); this fixture stores K X + 0.5.
  EXPECT_NEAR(o.u, scene.fx * x.x() / x.z() + scene.cx + 0.5, 1e-6);
}

TEST(SparseEval, MalformedFilesNameTheLine) {
  const fs::path root = m3vs::testing::CreateTestDir();
  WriteText(root / "a.txt", "0 1 2 3\n0 1 2\n");
  try {
    ReadSparseObservations(root / "a.txt");
    FAIL();
  } catch (const FormatError& e) {
    EXPECT_NE(std::string(e.what()).find("a.txt:2"), std::string::npos) << e.what();
  }
  WriteText(root / "b.txt", "0 1 2 -3\n");
  EXPECT_THROW(ReadSparseObservations(root / "b.txt"), FormatError);
  WriteText(root / "c.txt", "0 1 nan 3\n");
  EXPECT_THROW(ReadSparseObservations(root / "c.txt"), FormatError);
  WriteText(root / "d.txt", "# nothing\n");
  EXPECT_THROW(ReadSparseObservations(root / "d.txt"), FormatError);
}

}  // namespace
}  // namespace m3vs::eval
