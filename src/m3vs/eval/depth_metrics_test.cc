#include "m3vs/eval/depth_metrics.h"

#include <gtest/gtest.h>
#include <nlohmann/json.hpp>
#include <opencv2/core.hpp>

#include <fstream>

#include "m3vs/io/image.h"
#include "m3vs/io/layout.h"
#include "m3vs/io/mvsnet_cam.h"
#include "m3vs/io/pfm.h"
#include "m3vs/util/errors.h"

#include "tests/testing.h"

namespace m3vs::eval {
namespace {

// gt = 500 everywhere; the estimate's errors on the first row: 0, 1, 2, 3, 5, 9, -4, 8.5.
void MakePair(cv::Mat* est, cv::Mat* gt) {
  *gt = cv::Mat(2, 8, CV_32FC1, cv::Scalar(500.f));
  *est = gt->clone();
  const float errors[8] = {0, 1, 2, 3, 5, 9, -4, 8.5f};
  for (int u = 0; u < 8; ++u) est->at<float>(0, u) += errors[u];
  gt->row(1).setTo(0.f);  // no GT on the second row
}

TEST(DepthMetrics, HandComputedView) {
  cv::Mat est, gt;
  MakePair(&est, &gt);
  DepthMetricsOptions o;
  cv::Mat err;
  const DepthViewMetrics m = ComputeDepthViewMetrics(est, gt, {}, 2.5, 425, 192, o, &err);
  EXPECT_EQ(m.pixels, 8);
  EXPECT_DOUBLE_EQ(m.mae, (0 + 1 + 2 + 3 + 5 + 9 + 4 + 8.5) / 8.0);
  ASSERT_EQ(m.within.size(), 3u);
  EXPECT_DOUBLE_EQ(m.within[0], 3 / 8.0);  // <= 2: 0, 1, 2
  EXPECT_DOUBLE_EQ(m.within[1], 5 / 8.0);  // <= 4: + 3, -4
  EXPECT_DOUBLE_EQ(m.within[2], 6 / 8.0);  // <= 8: + 5
  ASSERT_EQ(m.within_interval.size(), 2u);
  EXPECT_DOUBLE_EQ(m.within_interval[0], 3 / 8.0);  // <= 2.5
  EXPECT_DOUBLE_EQ(m.within_interval[1], 6 / 8.0);  // <= 7.5
  EXPECT_TRUE(std::isnan(err.at<float>(1, 0)));
  EXPECT_FLOAT_EQ(err.at<float>(0, 5), 9.f);
  // Without an interval there are no interval metrics.
  EXPECT_TRUE(ComputeDepthViewMetrics(est, gt, {}, 0, 0, 192, o).within_interval.empty());
  // Confidence mask (strict) and M3VSNet range mask.
  cv::Mat conf(2, 8, CV_32FC1, cv::Scalar(0.9f));
  conf.at<float>(0, 5) = 0.5f;
  o.confidence_threshold = 0.5;
  const DepthViewMetrics c = ComputeDepthViewMetrics(est, gt, conf, 2.5, 425, 192, o);
  EXPECT_EQ(c.pixels, 7);
  o.confidence_threshold = -1;
  o.range_mask = true;
  cv::Mat gt2 = gt.clone();
  gt2.at<float>(0, 0) = 426.f;   // below depth_min + interval = 427.5
  gt2.at<float>(0, 1) = 900.5f;  // above 425 + 190 * 2.5 = 900
  EXPECT_EQ(ComputeDepthViewMetrics(est, gt2, {}, 2.5, 425, 192, o).pixels, 6);
}

TEST(DepthMetrics, HigherResolutionGtIsSampledAtTheScaledPixel) {
  cv::Mat est, gt;
  MakePair(&est, &gt);
  // GT at 2x (plus one extra cropped row): pixel (u, v) of the estimate is GT pixel (2u, 2v).
  cv::Mat big(5, 16, CV_32FC1, cv::Scalar(-1.f));
  for (int v = 0; v < 2; ++v)
    for (int u = 0; u < 8; ++u) big.at<float>(2 * v, 2 * u) = gt.at<float>(v, u);
  DepthMetricsOptions o;
  const DepthViewMetrics a = ComputeDepthViewMetrics(est, gt, {}, 0, 0, 192, o);
  const DepthViewMetrics b = ComputeDepthViewMetrics(est, big, {}, 0, 0, 192, o);
  EXPECT_EQ(a.pixels, b.pixels);
  EXPECT_DOUBLE_EQ(a.mae, b.mae);
  EXPECT_THROW(
      ComputeDepthViewMetrics(est, cv::Mat(3, 7, CV_32FC1, cv::Scalar(1.f)), {}, 0, 0, 192, o),
      DataError);
  EXPECT_THROW(ComputeDepthViewMetrics(est, gt, cv::Mat(1, 1, CV_32FC1), 0, 0, 192, o), DataError);
  DepthMetricsOptions bad;
  bad.thresholds = {-1};
  EXPECT_THROW(bad.Check(), InvalidArgument);
}

TEST(DepthMetrics, MeanOfViewsDiffersFromPooled) {
  DepthViewMetrics a, b;
  a.pixels = 1;
  a.mae = 10;
  a.sum_abs_error = 10;
  a.within = {0.0};
  a.within_count = {0};
  b.pixels = 3;
  b.mae = 2;
  b.sum_abs_error = 6;
  b.within = {1.0};
  b.within_count = {3};
  DepthMetricsOptions o;
  o.thresholds = {4};
  o.interval_thresholds = {};
  const DepthMetrics s = SummarizeDepthMetrics({a, b}, o);
  EXPECT_DOUBLE_EQ(s.mae_mean, 6.0);
  EXPECT_DOUBLE_EQ(s.mae_pooled, 4.0);
  EXPECT_DOUBLE_EQ(s.within_mean[0], 0.5);
  EXPECT_DOUBLE_EQ(s.within_pooled[0], 0.75);
  EXPECT_EQ(s.pixels, 4);
}

TEST(DepthMetrics, FolderEvaluationWritesJsonAndErrorMaps) {
  const auto dir = m3vs::testing::CreateTestDir();
  cv::Mat est, gt;
  MakePair(&est, &gt);
  io::WritePfm(dir / "pred" / "depth_est" / "00000003.pfm", est);
  io::WritePfm(dir / "gt" / "00000003.pfm", gt);
  DepthMetricsOptions o;
  o.interval = 2.5;
  const DepthMetrics m = EvaluateDepthFolder(dir / "pred", dir / "gt", dir / "out", o);
  ASSERT_EQ(m.views.size(), 1u);
  EXPECT_EQ(m.views[0].id, 3);
  EXPECT_DOUBLE_EQ(m.within_mean[0], 3 / 8.0);
  std::ifstream in(dir / "out" / "depth_metrics.json");
  const nlohmann::json j = nlohmann::json::parse(in);
  EXPECT_DOUBLE_EQ(j["pooled"]["within"]["<=2"].get<double>(), 3 / 8.0);
  EXPECT_DOUBLE_EQ(j["mean_of_views"]["within_interval"]["<=1 interval"].get<double>(), 3 / 8.0);
  const cv::Mat png = io::ReadImage(dir / "out" / "error_maps" / "00000003.png");
  EXPECT_EQ(png.size(), est.size());
  EXPECT_EQ(png.at<cv::Vec3b>(1, 0), cv::Vec3b(0, 0, 0));  // not evaluated: black
  // A view without GT is a DataError.
  io::WritePfm(dir / "pred" / "depth_est" / "00000004.pfm", est);
  EXPECT_THROW(EvaluateDepthFolder(dir / "pred", dir / "gt", dir / "out", o), DataError);
}

// The interval of a scan's view is its cam interval times interval_scale (inference's hypothesis
// step), for the interval metrics and the range mask alike.
TEST(DepthMetrics, FolderEvaluationScalesTheCamInterval) {
  const auto dir = m3vs::testing::CreateTestDir();
  cv::Mat est, gt;
  MakePair(&est, &gt);
  gt.at<float>(0, 0) = est.at<float>(0, 0) = 429.f;  // error 0; inside the range only for s = 1
  const io::ScanLayout scan{dir / "scan"};
  io::WritePfm(scan.GtDepthPath(0), gt);
  io::WritePfm(dir / "pred" / "depth_est" / "00000000.pfm", est);
  io::MvsCamera cam;
  cam.depth_min = 425;
  cam.depth_interval = 2.5;
  io::WriteMvsCamera(scan.CameraPath(0), cam);
  DepthMetricsOptions o;
  o.write_error_maps = false;
  EXPECT_DOUBLE_EQ(o.interval_scale, 1.06);  // `m3vs infer`'s default
  o.interval_scale = 1.0;
  const DepthMetrics raw = EvaluateDepthFolder(dir / "pred", scan.root, dir / "out", o);
  o.interval_scale = 2.0;
  const DepthMetrics scaled = EvaluateDepthFolder(dir / "pred", scan.root, dir / "out", o);
  EXPECT_DOUBLE_EQ(raw.views[0].interval, 2.5);
  EXPECT_DOUBLE_EQ(scaled.views[0].interval, 5.0);
  // Errors 0, 1, 2, 3, 5, 9, -4, 8.5: <= 1 and 3 intervals of 2.5, then of 5.
  EXPECT_DOUBLE_EQ(raw.within_interval_mean[0], 3 / 8.0);
  EXPECT_DOUBLE_EQ(raw.within_interval_mean[1], 6 / 8.0);
  EXPECT_DOUBLE_EQ(scaled.within_interval_mean[0], 6 / 8.0);
  EXPECT_DOUBLE_EQ(scaled.within_interval_mean[1], 8 / 8.0);
  // Scaling the interval by 2 = doubling the interval thresholds at scale 1.
  o.interval_scale = 1.0;
  o.interval_thresholds = {2.0, 6.0};
  const DepthMetrics doubled = EvaluateDepthFolder(dir / "pred", scan.root, dir / "out", o);
  EXPECT_EQ(doubled.within_interval_mean, scaled.within_interval_mean);
  // The scale-independent metrics do not change.
  EXPECT_EQ(raw.within_mean, scaled.within_mean);
  // Range mask: gt 429 > 425 + 2.5 is kept at s = 1, but not > 425 + 5 at s = 2.
  o.interval_thresholds = {1.0, 3.0};
  o.range_mask = true;
  EXPECT_EQ(EvaluateDepthFolder(dir / "pred", scan.root, dir / "out", o).pixels, 8);
  o.interval_scale = 2.0;
  EXPECT_EQ(EvaluateDepthFolder(dir / "pred", scan.root, dir / "out", o).pixels, 7);
  // An explicit --interval is the scaled interval already.
  o.range_mask = false;
  o.interval = 2.5;
  EXPECT_DOUBLE_EQ(EvaluateDepthFolder(dir / "pred", scan.root, dir / "out", o).views[0].interval,
                   2.5);
  o.interval_scale = 0;
  EXPECT_THROW(o.Check(), InvalidArgument);
}

// GT at 4x with the estimate a crop of it: estimate pixel (u, v) is GT pixel (4u + 4, 4v + 2).
// Every other GT pixel is 1000, so sampling anywhere else changes the numbers.
cv::Mat CroppedGt(const cv::Mat& gt) {
  cv::Mat big(12, 40, CV_32FC1, cv::Scalar(1000.f));
  for (int v = 0; v < gt.rows; ++v)
    for (int u = 0; u < gt.cols; ++u) big.at<float>(4 * v + 2, 4 * u + 4) = gt.at<float>(v, u);
  return big;
}

TEST(DepthMetrics, GtPixelMapFromCamerasPlacesACroppedEstimate) {
  Eigen::Matrix3d k_gt;
  k_gt << 100, 0, 20, 0, 100, 6, 0, 0, 1;
  io::MvsCamera gt_cam;
  gt_cam.K = k_gt;
  const GtPixelMap map = GtPixelMapFromCameras(gt_cam.Scaled(0.25, 0.25).Cropped(1, 0.5).K, k_gt);
  EXPECT_DOUBLE_EQ(map.sx, 4);
  EXPECT_DOUBLE_EQ(map.sy, 4);
  EXPECT_DOUBLE_EQ(map.ox, 4);
  EXPECT_DOUBLE_EQ(map.oy, 2);
  EXPECT_THROW(GtPixelMapFromCameras(Eigen::Matrix3d::Zero(), k_gt), DataError);
  cv::Mat est, gt;
  MakePair(&est, &gt);
  const cv::Mat big = CroppedGt(gt);
  DepthMetricsOptions o;
  const DepthViewMetrics a = ComputeDepthViewMetrics(est, gt, {}, 0, 0, 192, o);
  const DepthViewMetrics b = ComputeDepthViewMetrics(est, big, {}, 0, 0, 192, o, nullptr, &map);
  EXPECT_EQ(b.pixels, a.pixels);
  EXPECT_DOUBLE_EQ(b.mae, a.mae);
  // The size rule (factor 40 / 8 = 5) samples the wrong pixels.
  EXPECT_GT(ComputeDepthViewMetrics(est, big, {}, 0, 0, 192, o).mae, 100);
  // Pixels mapped outside the GT are not evaluated.
  GtPixelMap shifted = map;
  shifted.ox = 12;  // column 4u + 12 >= 40 for u = 7
  shifted.oy = 9;   // row 4v + 9 >= 12 for v = 1
  EXPECT_EQ(ComputeDepthViewMetrics(est, big, {}, 0, 0, 192, o, nullptr, &shifted).pixels, 7);
}

TEST(DepthMetrics, FolderEvaluationUsesDepthsCamsAndWarnsWithout) {
  const auto dir = m3vs::testing::CreateTestDir();
  cv::Mat est, gt;
  MakePair(&est, &gt);
  const io::ScanLayout scan{dir / "scan"};
  const io::DepthsLayout depths{dir / "pred"};
  io::WritePfm(scan.GtDepthPath(0), CroppedGt(gt));
  io::WritePfm(depths.DepthPath(0), est);
  // The image is 80x24 (the GT at half its resolution), so the scan cam's K is for 80x24.
  io::WriteImage(scan.ImagePath(0), cv::Mat(24, 80, CV_8UC3, cv::Scalar(0, 0, 0)));
  io::MvsCamera cam;
  cam.cam_from_world(0, 3) = 3.0;
  cam.K << 200, 0, 40, 0, 200, 12, 0, 0, 1;
  cam.depth_min = 425;
  cam.depth_interval = 2.5;
  io::WriteMvsCamera(scan.CameraPath(0), cam);
  DepthMetricsOptions o;
  o.write_error_maps = false;
  cv::Mat small_est, small_gt;
  MakePair(&small_est, &small_gt);
  const double expected_mae = ComputeDepthViewMetrics(small_est, small_gt, {}, 0, 0, 192, o).mae;

  // Old folder: one warning naming it, and the size rule.
  ::testing::internal::CaptureStderr();
  const DepthMetrics old = EvaluateDepthFolder(depths.root, scan.root, dir / "out", o);
  const std::string log = ::testing::internal::GetCapturedStderr();
  const std::string warning = "no cams/ folder in " + depths.root.string();
  ASSERT_NE(log.find(warning), std::string::npos) << log;
  EXPECT_EQ(log.find("cams/", log.find(warning) + warning.size()), std::string::npos) << log;
  EXPECT_GT(old.mae_mean, 100);

  // With the depth map's camera (K/8 of the image grid, cropped by (1, 0.5) depth pixels).
  io::WriteMvsCamera(depths.CameraPath(0), cam.Scaled(0.125, 0.125).Cropped(1, 0.5));
  ::testing::internal::CaptureStderr();
  const DepthMetrics m = EvaluateDepthFolder(depths.root, scan.root, dir / "out", o);
  EXPECT_EQ(::testing::internal::GetCapturedStderr().find("cams/"), std::string::npos);
  EXPECT_EQ(m.pixels, 8);
  EXPECT_DOUBLE_EQ(m.mae_mean, expected_mae);
  EXPECT_DOUBLE_EQ(m.views[0].interval, 2.5 * 1.06);

  // A camera of another pose, or a missing one, is a DataError.
  io::MvsCamera other = cam.Scaled(0.125, 0.125);
  other.cam_from_world(0, 3) = 4.0;
  io::WriteMvsCamera(depths.CameraPath(0), other);
  EXPECT_THROW(EvaluateDepthFolder(depths.root, scan.root, dir / "out", o), DataError);
  std::filesystem::remove(depths.CameraPath(0));
  EXPECT_THROW(EvaluateDepthFolder(depths.root, scan.root, dir / "out", o), DataError);
}

}  // namespace
}  // namespace m3vs::eval
