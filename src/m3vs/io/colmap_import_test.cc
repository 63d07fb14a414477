#include "m3vs/io/colmap_import.h"

#include <gtest/gtest.h>
#include <opencv2/core.hpp>

#include <Eigen/Geometry>
#include <algorithm>
#include <cmath>
#include <string>

#include "m3vs/io/image.h"
#include "m3vs/io/layout.h"
#include "m3vs/util/errors.h"
#include "m3vs/util/file_utils.h"

#include "tests/fixtures/colmap_test_scene.h"
#include "tests/testing.h"

namespace m3vs::io {
namespace {
namespace fs = std::filesystem;

double DepthIn(const ColmapImage& im, const Eigen::Vector3d& X) {
  return (im.Rotation() * X + Eigen::Vector3d(im.tvec[0], im.tvec[1], im.tvec[2])).z();
}

TEST(ColmapImport, DepthRangeBracketsTheObservedDepths) {
  const testing::SyntheticColmapScene scene = testing::MakeSyntheticColmapScene(5, 200);
  ColmapImportOptions all;
  all.depth_quantile_low = 0.0;
  all.depth_quantile_high = 1.0;
  const ColmapConversion full = ConvertColmapModel(scene.model, all);
  const ColmapConversion robust = ConvertColmapModel(scene.model, {});
  ASSERT_EQ(full.cameras.size(), 5u);
  for (int i = 0; i < 5; ++i) {
    const ColmapImage& im = scene.model.images.at(full.image_ids[i]);
    std::vector<double> z;
    for (const auto& [id, pt] : scene.model.points3d) z.push_back(DepthIn(im, pt.xyz));
    std::sort(z.begin(), z.end());
    // Quantiles 0 / 1: exactly the nearest and farthest point.
    EXPECT_DOUBLE_EQ(full.cameras[i].depth_min, z.front());
    EXPECT_DOUBLE_EQ(*full.cameras[i].depth_max, z.back());
    // Defaults (colmap2mvsnet): z[int(0.01 n)] and z[int(0.99 n)], n = 200 -> z[2], z[198].
    EXPECT_DOUBLE_EQ(robust.cameras[i].depth_min, z[2]);
    EXPECT_DOUBLE_EQ(*robust.cameras[i].depth_max, z[198]);
    // Inverse-depth rule, by hand, and the interval that spans [min, max] in num - 1 steps.
    const double dmin = z[2], dmax = z[198], f = scene.fx;
    const double num = (1 / dmin - 1 / dmax) / (1 / dmin - 1 / (dmin + dmin / f));
    EXPECT_NEAR(*robust.cameras[i].depth_num, num, 1e-9 * num);
    EXPECT_NEAR(
        robust.cameras[i].depth_min + robust.cameras[i].depth_interval * (num - 1), dmax, 1e-9);
    EXPECT_EQ(robust.num_points[i], 200);
    // E and K carried over exactly (no half-pixel shift).
    EXPECT_EQ(full.cameras[i].cam_from_world, im.CamFromWorld());
    EXPECT_EQ(full.cameras[i].K(0, 0), scene.fx);
    EXPECT_EQ(full.cameras[i].K(1, 1), scene.fy);
    EXPECT_EQ(full.cameras[i].K(0, 2), scene.cx);
    EXPECT_EQ(full.cameras[i].K(1, 2), scene.cy);
  }
  // Ascending image ids.
  EXPECT_TRUE(std::is_sorted(full.image_ids.begin(), full.image_ids.end()));
  EXPECT_EQ(full.image_ids.front(), 3u);
}

TEST(ColmapImport, FixedDepthCountAndIntervalScale) {
  const testing::SyntheticColmapScene scene = testing::MakeSyntheticColmapScene(3, 50);
  ColmapImportOptions options;
  options.depth_num = 192;
  options.interval_scale = 1.06;
  const ColmapConversion conv = ConvertColmapModel(scene.model, options);
  for (const MvsCamera& cam : conv.cameras) {
    EXPECT_EQ(*cam.depth_num, 192.0);
    EXPECT_NEAR(cam.depth_interval, (*cam.depth_max - cam.depth_min) / 191.0 / 1.06, 1e-12);
  }
}

// Four cameras on a circle of radius 10 around the origin, at angles 0, 5, 15 and -3 degrees;
// point P (origin) seen by all, Q (origin) by views 1 and 2; one private point per view (for a
// non-degenerate depth range, no score). Hand-computed scores:
//   s01 = 1, s02 = e^-0.5, s03 = e^-2, s12 = 2 e^-0.125, s13 = e^-0.045, s23 = e^-0.845.
TEST(ColmapImport, PairScoresMatchHandComputedCase) {
  ColmapModel model;
  const double angles[4] = {0.0, 5.0, 15.0, -3.0};
  model.cameras[1] = {
      1, static_cast<int>(ColmapCameraModel::kSimplePinhole), 100, 80, {90.0, 50.0, 40.0}};
  for (int k = 0; k < 4; ++k) {
    const double a = angles[k] * M_PI / 180.0;
    const Eigen::Vector3d c(10 * std::sin(a), -10 * std::cos(a), 0.0);
    const Eigen::Matrix3d R = testing::LookAt(c, Eigen::Vector3d::Zero());
    const Eigen::Quaterniond q(R);
    const Eigen::Vector3d t = -R * c;
    ColmapImage im;
    im.image_id = 10 + k;  // mvs index k
    im.qvec = {q.w(), q.x(), q.y(), q.z()};
    im.tvec = {t.x(), t.y(), t.z()};
    im.camera_id = 1;
    im.name = std::to_string(k) + ".jpg";
    im.points2d = {{50, 40, 1}, {50, 40, 100 + k}};
    if (k == 1 || k == 2) im.points2d.push_back({50, 40, 2});
    model.images[im.image_id] = im;
    ColmapPoint3D own;
    own.point3d_id = 100 + k;
    own.xyz = -0.5 * c.normalized();  // behind the origin, on the optical axis: depth 10.5
    own.track = {{im.image_id, 1}};
    model.points3d[own.point3d_id] = own;
  }
  model.points3d[1] = {
      1, Eigen::Vector3d::Zero(), {0, 0, 0}, 0.0, {{10, 0}, {11, 0}, {12, 0}, {13, 0}}};
  model.points3d[2] = {2, Eigen::Vector3d::Zero(), {0, 0, 0}, 0.0, {{11, 2}, {12, 2}}};
  const ColmapConversion conv = ConvertColmapModel(model, {});
  const double s01 = 1, s02 = std::exp(-0.5), s03 = std::exp(-2.0), s12 = 2 * std::exp(-0.125),
               s13 = std::exp(-0.045), s23 = std::exp(-0.845);
  const std::vector<std::vector<std::pair<int, double>>> expected = {
      {{1, s01}, {2, s02}, {3, s03}},
      {{2, s12}, {0, s01}, {3, s13}},
      {{1, s12}, {0, s02}, {3, s23}},
      {{1, s13}, {2, s23}, {0, s03}},
  };
  ASSERT_EQ(conv.pairs.views.size(), 4u);
  for (int i = 0; i < 4; ++i) {
    const ViewPair& v = conv.pairs.views[i];
    EXPECT_EQ(v.ref_id, i);
    ASSERT_EQ(v.sources.size(), 3u) << "view " << i;  // never itself
    for (int k = 0; k < 3; ++k) {
      EXPECT_EQ(v.sources[k].first, expected[i][k].first) << "view " << i << " rank " << k;
      EXPECT_NEAR(v.sources[k].second, expected[i][k].second, 1e-9) << "view " << i;
    }
  }
  EXPECT_DOUBLE_EQ(conv.cameras[0].depth_min, 10.0);
  EXPECT_NEAR(*conv.cameras[0].depth_max, 10.5, 1e-12);
  // num_sources truncates.
  ColmapImportOptions two;
  two.num_sources = 2;
  EXPECT_EQ(ConvertColmapModel(model, two).pairs.views[3].sources.size(), 2u);
}

TEST(ColmapImport, NonPinholeCamerasAreRejectedWithUndistorterHint) {
  testing::SyntheticColmapScene scene = testing::MakeSyntheticColmapScene(3, 10);
  ColmapCamera& cam = scene.model.cameras.begin()->second;
  cam.model_id = static_cast<int>(ColmapCameraModel::kOpenCv);
  cam.params = {300, 300, 160, 120, 0.01, 0, 0, 0};
  try {
    ConvertColmapModel(scene.model, {});
    FAIL() << "expected DataError";
  } catch (const DataError& e) {
    const std::string what = e.what();
    EXPECT_NE(what.find("OPENCV"), std::string::npos) << what;
    EXPECT_NE(what.find("colmap image_undistorter"), std::string::npos) << what;
  }
}

TEST(ColmapImport, ImagesWithoutPointsAndBadOptionsAreErrors) {
  testing::SyntheticColmapScene scene = testing::MakeSyntheticColmapScene(3, 10);
  scene.model.images.begin()->second.points2d.resize(1);  // only the untriangulated one
  EXPECT_THROW(ConvertColmapModel(scene.model, {}), DataError);
  ColmapImportOptions bad;
  bad.depth_num = 1;
  EXPECT_THROW(bad.Check(), InvalidArgument);
  bad = {};
  bad.depth_quantile_low = 0.5;
  bad.depth_quantile_high = 0.4;
  EXPECT_THROW(bad.Check(), InvalidArgument);
  EXPECT_NE(ColmapImportOptions{}.ToString().find("inverse-depth"), std::string::npos);
}

TEST(ColmapImport, WritesAScanFolder) {
  const fs::path dir = m3vs::testing::CreateTestDir();
  const testing::SyntheticColmapScene scene = testing::MakeSyntheticColmapScene(4, 30);
  WriteColmapModel(dir / "sparse", scene.model, ColmapFormat::kBinary);
  for (const auto& [id, im] : scene.model.images) {
    cv::Mat image(240, 320, CV_8UC3, cv::Scalar(id, 2 * id, 3 * id));
    WriteImage(dir / "images" / im.name, image);
  }
  ColmapImportOptions options;
  options.progress = false;
  const ColmapImportResult result =
      ImportColmap(dir / "sparse", dir / "images", dir / "scan1", options);
  EXPECT_EQ(result.num_views, 4);
  EXPECT_EQ(DetectLayout(dir / "scan1"), LayoutKind::kScan);
  const ScanLayout layout{dir / "scan1"};
  const PairFile pairs = ReadPairFile(layout.PairPath());
  ASSERT_EQ(pairs.views.size(), 4u);
  EXPECT_EQ(pairs.views[2].sources.size(), 3u);
  for (int i = 0; i < 4; ++i) {
    const uint32_t id = result.conversion.image_ids[i];
    const MvsCamera cam = ReadMvsCamera(layout.CameraPath(i));
    EXPECT_LT((cam.cam_from_world - scene.model.images.at(id).CamFromWorld()).cwiseAbs().maxCoeff(),
              1e-12);
    EXPECT_EQ(cam.K(0, 2), scene.cx);
    ASSERT_TRUE(cam.depth_max.has_value());
    EXPECT_NEAR(*cam.depth_max, *result.conversion.cameras[i].depth_max, 1e-9);
    // Lossless: PNG sources are written as PNG with the same pixels.
    const cv::Mat back = ReadImage(layout.ImagePath(i));
    EXPECT_EQ(back.at<cv::Vec3b>(5, 5), cv::Vec3b(id, 2 * id, 3 * id));
  }
  const std::string ids = ReadFileToString(dir / "scan1" / "image_ids.txt");
  EXPECT_NE(ids.find("\n0 3 img_3.png\n"), std::string::npos) << ids;
  EXPECT_NE(ids.find("\n3 15 img_15.png\n"), std::string::npos) << ids;

  // A wrong-size image and a missing image are errors naming the file.
  WriteImage(dir / "images" / "img_7.png", cv::Mat(10, 10, CV_8UC3, cv::Scalar(0, 0, 0)));
  EXPECT_THROW(ImportColmap(dir / "sparse", dir / "images", dir / "scan2", options), DataError);
  fs::remove(dir / "images" / "img_7.png");
  try {
    ImportColmap(dir / "sparse", dir / "images", dir / "scan3", options);
    FAIL() << "expected IoError";
  } catch (const IoError& e) {
    EXPECT_NE(std::string(e.what()).find("img_7.png"), std::string::npos) << e.what();
  }
}

TEST(ColmapImport, JpegSourcesAreCopiedByteForByte) {
  const fs::path dir = m3vs::testing::CreateTestDir();
  testing::SyntheticColmapScene scene = testing::MakeSyntheticColmapScene(2, 10);
  for (auto& [id, im] : scene.model.images) {
    im.name = "sub/" + std::to_string(id) + ".JPG";
    cv::Mat image(240, 320, CV_8UC3);
    cv::randu(image, 0, 255);
    WriteImage(dir / "images" / im.name, image, 80);
  }
  WriteColmapModel(dir / "sparse", scene.model, ColmapFormat::kText);
  ColmapImportOptions options;
  options.progress = false;
  const ColmapImportResult r = ImportColmap(dir / "sparse", dir / "images", dir / "scan", options);
  for (int i = 0; i < 2; ++i) {
    const std::string& name = scene.model.images.at(r.conversion.image_ids[i]).name;
    char stem[16];
    std::snprintf(stem, sizeof(stem), "%08d.jpg", i);
    EXPECT_EQ(ReadFileToString(dir / "scan" / "images" / stem),
              ReadFileToString(dir / "images" / name));
  }
}

}  // namespace
}  // namespace m3vs::io
