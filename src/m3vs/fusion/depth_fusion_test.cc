#include "m3vs/fusion/depth_fusion.h"

#include <gtest/gtest.h>
#include <opencv2/core.hpp>

#include <algorithm>
#include <cstdio>
#include <numeric>

#include "m3vs/fusion/consistency.h"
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

constexpr int kImageW = 256, kImageH = 192, kDepthW = 64, kDepthH = 48;

struct Scene {
  AnalyticScene geometry;
  std::vector<FusionView> views;
  io::PairFile pairs;
};

Scene MakeScene(bool normals = false, int num_sources = 4) {
  Scene s;
  const auto cams = testing::CapCameras(3, 3, 5.0, 0.25, 300.0, 128.0, 96.0);
  for (size_t i = 0; i < cams.size(); ++i)
    s.views.push_back(testing::RenderView(s.geometry,
                                          cams[i],
                                          static_cast<int>(i),
                                          {kImageW, kImageH},
                                          {kDepthW, kDepthH},
                                          normals,
                                          true));
  s.pairs = testing::NearestPairs(cams, num_sources);
  return s;
}

using testing::QuietOptions;

std::vector<double> SurfaceDistances(const io::PointCloud& cloud, const AnalyticScene& scene) {
  std::vector<double> d;
  for (const auto& p : cloud.points) d.push_back(scene.Distance(p.cast<double>()));
  return d;
}

double Percentile(std::vector<double> v, double q) {
  std::sort(v.begin(), v.end());
  return v[static_cast<size_t>(q * (v.size() - 1))];
}

int64_t CountFused(const FusionResult& r) {
  int64_t n = 0;
  for (const auto& s : r.stats) n += s.fused;
  return n;
}

TEST(DepthFusion, ExactDepthsFuseOntoTheSurface) {
  const Scene s = MakeScene();
  const FusionResult r = FuseDepthMaps(s.views, s.pairs, QuietOptions());
  ASSERT_EQ(r.stats.size(), 9u);
  ASSERT_EQ(static_cast<int64_t>(r.cloud.size()), CountFused(r));
  ASSERT_EQ(r.cloud.colors.size(), r.cloud.size());
  EXPECT_TRUE(r.cloud.normals.empty());
  // Accuracy: every fused point lies on the analytic surface (bilinear interpolation of exact
  // depths on the sphere and at silhouettes is the only error).
  const std::vector<double> dist = SurfaceDistances(r.cloud, s.geometry);
  const double mean = std::accumulate(dist.begin(), dist.end(), 0.0) / dist.size();
  EXPECT_LT(mean, 2e-3);
  EXPECT_LT(Percentile(dist, 0.99), 1e-2);
  // Completeness: most pixels with a depth survive, and the front of the sphere is covered.
  int64_t valid = 0;
  for (const auto& st : r.stats) valid += st.valid;
  EXPECT_GT(static_cast<double>(r.cloud.size()) / valid, 0.65);
  // Per pixel of the centre view: the analytic answer is "kept iff the surface point is visible
  // (in the image and unoccluded) in >= 3 of the 4 sources"; only silhouette pixels, where
  // bilinear sampling blends two surfaces, may differ.
  {
    FusionOptions o = QuietOptions();
    o.keep_masks = true;
    const FusionResult rm = FuseDepthMaps(s.views, s.pairs, o);
    const cv::Mat& kept = rm.masks[4].final;
    const FusionView& ref = s.views[4];
    const io::MvsCamera ref_cam = ref.camera.Scaled(0.25, 0.25);
    const BackProjection back = ComputeBackProjection(ref_cam);
    int expected = 0, agree = 0, extra = 0;
    for (int y = 0; y < kDepthH; ++y) {
      for (int x = 0; x < kDepthW; ++x) {
        const double d = ref.depth.at<float>(y, x);
        if (d <= 0) continue;
        const Eigen::Vector3d X =
            d * (back.world_from_pixel * Eigen::Vector3d(x, y, 1)) + back.world_offset;
        int visible = 0;
        bool ambiguous = false;
        for (const auto& src : s.pairs.views[4].sources) {
          const io::MvsCamera c = s.views[src.first].camera.Scaled(0.25, 0.25);
          const Eigen::Matrix3d R = c.cam_from_world.topLeftCorner<3, 3>();
          const Eigen::Vector3d t = c.cam_from_world.topRightCorner<3, 1>();
          const Eigen::Vector3d q = c.K * (R * X + t);
          const double xs = q.x() / q.z(), ys = q.y() / q.z();
          if (xs < 0 || ys < 0 || xs > kDepthW - 1 || ys > kDepthH - 1) continue;
          Eigen::Vector3d n;
          const double hit = s.geometry.Hit(
              -R.transpose() * t, R.transpose() * c.K.inverse() * Eigen::Vector3d(xs, ys, 1), &n);
          visible += std::fabs(hit - q.z()) < 1e-4 * q.z();
          // Skip pixels whose bilinear taps in this source straddle a depth discontinuity.
          const cv::Mat& sd = s.views[src.first].depth;
          const int x0 = static_cast<int>(xs), y0 = static_cast<int>(ys);
          const int x1 = std::min(x0 + 1, kDepthW - 1), y1 = std::min(y0 + 1, kDepthH - 1);
          const float taps[4] = {sd.at<float>(y0, x0),
                                 sd.at<float>(y0, x1),
                                 sd.at<float>(y1, x0),
                                 sd.at<float>(y1, x1)};
          const auto [lo, hi] = std::minmax_element(taps, taps + 4);
          ambiguous |= *hi > 1.01f * *lo;
        }
        if (ambiguous) continue;
        const bool want = visible >= 3, got = kept.at<uint8_t>(y, x) != 0;
        expected += want;
        agree += want && got;
        extra += got && !want;
      }
    }
    EXPECT_GT(expected, 1000);
    EXPECT_GT(agree, 0.99 * expected);
    EXPECT_LT(extra, 0.02 * expected);
  }
  int covered = 0, samples = 0;
  for (int i = -6; i <= 6; ++i) {
    for (int j = -6; j <= 6; ++j) {
      const Eigen::Vector3d dir(0.1 * i, 0.1 * j, -1.0);
      const Eigen::Vector3d x =
          s.geometry.sphere_center + dir.normalized() * s.geometry.sphere_radius;
      double best = 1e9;
      for (const auto& p : r.cloud.points) best = std::min(best, (p.cast<double>() - x).norm());
      ++samples;
      covered += best < 0.05;  // about 0.7 depth-map pixels on the sphere
    }
  }
  EXPECT_EQ(covered, samples);
}

TEST(DepthFusion, CorruptedRegionIsRejected) {
  Scene s = MakeScene();
  FusionView& v = s.views[4];  // the centre camera
  const cv::Rect bad(20, 14, 20, 16);
  cv::Mat roi = v.depth(bad);
  roi *= 1.1;
  FusionOptions o = QuietOptions();
  o.keep_masks = true;
  const FusionResult r = FuseDepthMaps(s.views, s.pairs, o);
  ASSERT_EQ(r.masks.size(), 9u);
  const ViewMasks& m = r.masks[4];
  ASSERT_EQ(m.id, 4);
  EXPECT_EQ(cv::countNonZero(m.final(bad)), 0);
  EXPECT_EQ(cv::countNonZero(m.geo(bad)), 0);
  EXPECT_EQ(cv::countNonZero(m.photo(bad)), bad.area());
  // The rest of the view still fuses.
  EXPECT_GT(cv::countNonZero(m.final), 0.6 * (kDepthW * kDepthH - bad.area()));
  // No corrupted point survives anywhere (a 10% depth error is ~0.4 units off the surface).
  const std::vector<double> dist = SurfaceDistances(r.cloud, s.geometry);
  EXPECT_LT(*std::max_element(dist.begin(), dist.end()), 0.06);
}

TEST(DepthFusion, ConfidenceThresholdIsStrict) {
  Scene s = MakeScene();
  const cv::Rect low(5, 5, 10, 10), equal(30, 30, 8, 8);
  s.views[4].confidence(low).setTo(0.5f);
  s.views[4].confidence(equal).setTo(0.8f);  // conf > 0.8 is required
  FusionOptions o = QuietOptions();
  o.keep_masks = true;
  const FusionResult r = FuseDepthMaps(s.views, s.pairs, o);
  const ViewMasks& m = r.masks[4];
  EXPECT_EQ(cv::countNonZero(m.photo(low)), 0);
  EXPECT_EQ(cv::countNonZero(m.photo(equal)), 0);
  EXPECT_EQ(cv::countNonZero(m.final(low)), 0);
  EXPECT_EQ(cv::countNonZero(m.final(equal)), 0);
  EXPECT_GT(cv::countNonZero(m.geo(equal)), 0);  // keep_masks computes geo everywhere
  EXPECT_EQ(r.stats[4].photo, kDepthW * kDepthH - low.area() - equal.area());
}

// The per-scene rule: threshold = min(fixed, q-quantile of the valid pixels' confidences).
TEST(DepthFusion, SceneConfidenceQuantileLowersTheThresholdOfUnsureScenes) {
  Scene s = MakeScene();
  FusionOptions o = QuietOptions();
  o.keep_masks = true;
  o.confidence_quantile = 0;  // MVSNet's fixed filter
  // Every confidence 0.3 except a top-left block of 0.6 in each view: nothing passes 0.8.
  for (auto& v : s.views) {
    v.confidence.setTo(0.3f);
    v.confidence(cv::Rect(0, 0, 32, 24)).setTo(0.6f);  // a quarter of the pixels
  }
  EXPECT_EQ(CountFused(FuseDepthMaps(s.views, s.pairs, o)), 0);
  o.confidence_quantile = 0.8;  // the 80 % quantile: 0.6 (top quarter), but "> 0.6" is strict
  EXPECT_FLOAT_EQ(static_cast<float>(SceneConfidenceThreshold(s.views, o)), 0.6f);
  o.confidence_quantile = 0.5;  // the median: 0.3, so the 0.6 block passes
  const FusionResult r = FuseDepthMaps(s.views, s.pairs, o);
  EXPECT_FLOAT_EQ(static_cast<float>(r.confidence_threshold), 0.3f);
  EXPECT_EQ(r.stats[4].photo, 32 * 24);
  EXPECT_GT(CountFused(r), 0);
  // A confident scene keeps the fixed threshold.
  for (auto& v : s.views) v.confidence.setTo(0.95f);
  EXPECT_DOUBLE_EQ(SceneConfidenceThreshold(s.views, o), 0.8);
  o.confidence_quantile = 1.0;
  EXPECT_THROW(o.Check(), InvalidArgument);
}

TEST(DepthFusion, MinConsistentViewsCounts) {
  const Scene s = MakeScene(false, 4);
  FusionOptions o = QuietOptions();
  o.min_consistent_views = 5;  // more than the 4 sources: nothing can pass
  EXPECT_EQ(FuseDepthMaps(s.views, s.pairs, o).cloud.size(), 0u);
  o.min_consistent_views = 4;
  const size_t four = FuseDepthMaps(s.views, s.pairs, o).cloud.size();
  o.min_consistent_views = 1;
  const size_t one = FuseDepthMaps(s.views, s.pairs, o).cloud.size();
  EXPECT_GT(four, 0u);
  EXPECT_GT(one, four);
  o.num_sources = 2;  // only the first two pair.txt sources are checked
  o.min_consistent_views = 3;
  EXPECT_EQ(FuseDepthMaps(s.views, s.pairs, o).cloud.size(), 0u);
}

TEST(DepthFusion, SingleViewColoursAndPointsFollowTheScaledIntrinsics) {
  Scene s = MakeScene(true);
  io::PairFile one;
  one.views.push_back({4, {}});
  FusionOptions o = QuietOptions();
  o.min_consistent_views = 0;  // photometric mask only
  const FusionResult r = FuseDepthMaps(s.views, one, o);
  const FusionView& v = s.views[4];
  ASSERT_EQ(static_cast<int>(r.cloud.size()), cv::countNonZero(v.depth > 0));
  ASSERT_EQ(r.cloud.normals.size(), r.cloud.size());
  size_t k = 0;
  for (int y = 0; y < kDepthH; ++y) {
    for (int x = 0; x < kDepthW; ++x) {
      if (v.depth.at<float>(y, x) <= 0) continue;
      // Depth pixel (x, y) is image pixel (4x, 4y) for K/4.
      EXPECT_EQ(r.cloud.colors[k][0], (4 * x) % 256);
      EXPECT_EQ(r.cloud.colors[k][1], (4 * y) % 256);
      EXPECT_EQ(r.cloud.colors[k][2], 77);
      const Eigen::Vector3d p = r.cloud.points[k].cast<double>();
      EXPECT_LT(s.geometry.Distance(p), 1e-5);
      // Normals: rotated back to world, matching the analytic normal at the point.
      const bool on_sphere = std::fabs((p - s.geometry.sphere_center).norm() - 1.0) < 1e-4;
      const Eigen::Vector3d expected =
          on_sphere ? (p - s.geometry.sphere_center).normalized() : Eigen::Vector3d(0, 0, -1);
      EXPECT_GT(r.cloud.normals[k].cast<double>().dot(expected), 0.9999);
      ++k;
    }
  }
}

TEST(DepthFusion, DynamicConsistencyKeepsExactAndRejectsCorrupted) {
  Scene s = MakeScene(false, 8);
  const cv::Rect bad(20, 14, 20, 16);
  cv::Mat roi = s.views[4].depth(bad);
  roi *= 1.02;  // 2%: above every dynamic level (10/1300 = 0.77%)
  FusionOptions o = QuietOptions();
  o.method = FusionMethod::kDynamic;
  o.keep_masks = true;
  const FusionResult r = FuseDepthMaps(s.views, s.pairs, o);
  EXPECT_EQ(cv::countNonZero(r.masks[4].final(bad)), 0);
  const std::vector<double> dist = SurfaceDistances(r.cloud, s.geometry);
  const double mean = std::accumulate(dist.begin(), dist.end(), 0.0) / dist.size();
  EXPECT_LT(mean, 2e-3);
  int64_t valid = 0;
  for (const auto& st : r.stats) valid += st.valid;
  EXPECT_GT(static_cast<double>(r.cloud.size()) / valid, 0.7);
  // The fixed 1% check rejects (almost all of) the 2% region too.
  o.method = FusionMethod::kMvsnet;
  EXPECT_LT(cv::countNonZero(FuseDepthMaps(s.views, s.pairs, o).masks[4].final(bad)),
            0.02 * bad.area());
}

TEST(DynamicLevels, HandComputedCases) {
  double dist2[11], rel[11];
  for (int n = 0; n <= 10; ++n) {
    dist2[n] = (n * 0.25) * (n * 0.25);
    rel[n] = n / 1300.0;
  }
  EXPECT_EQ(MinimalPassingLevel(0.0, 0.0, dist2, rel, 2, 10), 2);
  EXPECT_EQ(MinimalPassingLevel(0.6 * 0.6, 0.0, dist2, rel, 2, 10), 3);  // 0.6 px < 0.75
  EXPECT_EQ(MinimalPassingLevel(0.5 * 0.5, 0.0, dist2, rel, 2, 10), 3);  // strict: 0.5 !< 0.5
  EXPECT_EQ(MinimalPassingLevel(0.1, 5.5 / 1300, dist2, rel, 2, 10), 6);
  EXPECT_EQ(MinimalPassingLevel(2.6 * 2.6, 0.0, dist2, rel, 2, 10), 0);  // beyond 2.5 px
  int count[11] = {0};
  count[2] = 2;  // two sources at level 2
  EXPECT_TRUE(DynamicConsistent(count, 2, 10));
  count[2] = 1;
  count[3] = 1;  // level 2: 1 < 2; level 3: 2 < 3
  EXPECT_FALSE(DynamicConsistent(count, 2, 10));
  count[3] = 2;  // level 3: 3 >= 3
  EXPECT_TRUE(DynamicConsistent(count, 2, 10));
  int loose[11] = {0};
  loose[10] = 9;  // nine sources, all only at the loosest level: 9 < 10
  EXPECT_FALSE(DynamicConsistent(loose, 2, 10));
  loose[10] = 10;
  EXPECT_TRUE(DynamicConsistent(loose, 2, 10));
  int capped[11] = {0};
  capped[3] = 2;  // two sources passing level 3, but with only 2 sources the top level is 2
  EXPECT_FALSE(DynamicConsistent(capped, 2, 2));
}

TEST(DepthFusion, BadInputsGiveTypedErrors) {
  Scene s = MakeScene();
  FusionOptions o = QuietOptions();
  {
    io::PairFile pairs = s.pairs;
    pairs.views[0].sources.emplace_back(42, 1.0);  // a source without a view
    o.num_sources = 0;
    EXPECT_THROW(FuseDepthMaps(s.views, pairs, o), DataError);
    o.num_sources = 10;
  }
  {
    std::vector<FusionView> views = s.views;
    views.erase(views.begin() + 2);
    EXPECT_THROW(FuseDepthMaps(views, s.pairs, o), DataError);
  }
  {
    std::vector<FusionView> views = s.views;
    views[1].confidence = cv::Mat(10, 10, CV_32FC1, cv::Scalar(1.f));
    EXPECT_THROW(FuseDepthMaps(views, s.pairs, o), DataError);
  }
  {
    std::vector<FusionView> views = s.views;
    views[1].image = cv::Mat(10, 10, CV_8UC3);
    EXPECT_THROW(FuseDepthMaps(views, s.pairs, o), DataError);
  }
  {
    std::vector<FusionView> views = s.views;
    views[3].depth.convertTo(views[3].depth, CV_64F);
    EXPECT_THROW(FuseDepthMaps(views, s.pairs, o), DataError);
  }
  {
    std::vector<FusionView> views = s.views;
    views.push_back(views[0]);  // duplicate id
    EXPECT_THROW(FuseDepthMaps(views, s.pairs, o), DataError);
  }
  EXPECT_THROW(FuseDepthMaps(s.views, io::PairFile{}, o), DataError);
  FusionOptions bad = o;
  bad.max_reproj_error = 0;
  EXPECT_THROW(FuseDepthMaps(s.views, s.pairs, bad), InvalidArgument);
  bad = o;
  bad.dynamic_min_level = 5;
  bad.dynamic_max_level = 4;
  EXPECT_THROW(bad.Check(), InvalidArgument);
  EXPECT_THROW(ParseFusionMethod("gipuma"), InvalidArgument);
  EXPECT_EQ(ParseFusionMethod("dypcd"), FusionMethod::kDynamic);
  EXPECT_NE(o.ToString().find("mvsnet"), std::string::npos);
}

// Writes the scene in the scan + DEPTHS layouts that `m3vs fuse` reads; DEPTHS/cams/ holds each
// view's depth_camera (written only when every view has one, as `m3vs infer` does).
void WriteScene(const Scene& s,
                const std::filesystem::path& scan,
                const std::filesystem::path& depths) {
  io::WritePairFile(scan / "pair.txt", s.pairs);
  const io::DepthsLayout out{depths};
  for (const FusionView& v : s.views) {
    char name[16];
    std::snprintf(name, sizeof(name), "%08d", v.id);
    io::WriteMvsCamera(scan / "cams" / (std::string(name) + "_cam.txt"), v.camera);
    io::WriteImage(scan / "images" / (std::string(name) + ".png"), v.image);
    io::WritePfm(out.DepthPath(v.id), v.depth);
    io::WritePfm(out.ConfidencePath(v.id), v.confidence);
    if (v.depth_camera) io::WriteMvsCamera(out.CameraPath(v.id), *v.depth_camera);
  }
}

TEST(FusionIo, LoadsTheScanLayoutAndMatchesInMemoryFusion) {
  const Scene s = MakeScene();
  const auto dir = m3vs::testing::CreateTestDir();
  WriteScene(s, dir / "scan", dir / "out");
  FusionLoadOptions lo;
  lo.show_progress = false;
  const FusionInputs in = LoadFusionInputs(dir / "scan", dir / "out", lo);
  EXPECT_TRUE(in.has_confidence);
  EXPECT_FALSE(in.has_normals);
  ASSERT_EQ(in.views.size(), s.views.size());
  FusionOptions o = QuietOptions();
  o.keep_masks = true;
  const FusionResult from_disk = FuseDepthMaps(in.views, in.pairs, o);
  const FusionResult in_memory = FuseDepthMaps(s.views, s.pairs, o);
  ASSERT_EQ(from_disk.cloud.size(), in_memory.cloud.size());
  for (size_t i = 0; i < from_disk.cloud.size(); ++i)
    ASSERT_LT((from_disk.cloud.points[i] - in_memory.cloud.points[i]).norm(), 1e-5f);
  WriteFusionMasks(dir / "mask", from_disk.masks);
  EXPECT_TRUE(std::filesystem::exists(dir / "mask" / "00000004_final.png"));
  const cv::Mat m = io::ReadImage(dir / "mask" / "00000004_geo.png", io::ImageColor::kGray);
  EXPECT_EQ(cv::countNonZero(m != from_disk.masks[4].geo), 0);

  // A missing depth map, a missing confidence map and a missing image are DataErrors.
  std::filesystem::remove(io::DepthsLayout{dir / "out"}.ConfidencePath(3));
  EXPECT_THROW(LoadFusionInputs(dir / "scan", dir / "out", lo), DataError);
  std::filesystem::remove(io::DepthsLayout{dir / "out"}.DepthPath(5));
  EXPECT_THROW(LoadFusionInputs(dir / "scan", dir / "out", lo), DataError);
  WriteScene(s, dir / "scan", dir / "out");
  std::filesystem::remove(dir / "scan" / "images" / "00000002.png");
  EXPECT_THROW(LoadFusionInputs(dir / "scan", dir / "out", lo), DataError);
  EXPECT_THROW(LoadFusionInputs(dir / "nope", dir / "out", lo), IoError);
}

}  // namespace
}  // namespace m3vs::fusion
