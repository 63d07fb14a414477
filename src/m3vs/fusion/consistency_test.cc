#include "m3vs/fusion/consistency.h"

#include <gtest/gtest.h>
#include <opencv2/core.hpp>
#include <opencv2/imgproc.hpp>

#include <random>

#include "m3vs/util/errors.h"

#include "tests/fixtures/fusion_test_scene.h"

namespace m3vs::fusion {
namespace {

TEST(RemapSampler, MatchesCvRemapBitForBit) {
  std::mt19937 rng(7);
  std::uniform_real_distribution<float> value(0.1f, 900.f);
  cv::Mat image(23, 31, CV_32FC1);
  for (int y = 0; y < image.rows; ++y)
    for (int x = 0; x < image.cols; ++x) image.at<float>(y, x) = value(rng);
  // Coordinates inside, on and beyond the border, plus exact 1/64 ties for the rounding.
  const int n = 4000;
  cv::Mat map_x(1, n, CV_32FC1), map_y(1, n, CV_32FC1);
  std::uniform_real_distribution<float> cx(-2.5f, image.cols + 1.5f), cy(-2.5f, image.rows + 1.5f);
  for (int i = 0; i < n; ++i) {
    float x = cx(rng), y = cy(rng);
    if (i % 5 == 0) x = std::round(x * 64.f) / 64.f;  // ties at 1/32 quantisation
    if (i % 7 == 0) y = std::round(y * 64.f) / 64.f;
    if (i % 11 == 0) x = -1.0f + (i % 3) * 0.5f;  // around the left edge
    if (i % 13 == 0) y = image.rows - 1.0f + (i % 4) * 0.25f;
    map_x.at<float>(0, i) = x;
    map_y.at<float>(0, i) = y;
  }
  cv::Mat expected;
  cv::remap(image, expected, map_x, map_y, cv::INTER_LINEAR, cv::BORDER_CONSTANT, cv::Scalar(0));
  const RemapSampler sampler;
  int mismatches = 0;
  for (int i = 0; i < n; ++i) {
    const float got = sampler.Sample(image, map_x.at<float>(0, i), map_y.at<float>(0, i));
    if (got != expected.at<float>(0, i)) {
      if (++mismatches < 5)
        ADD_FAILURE() << "at (" << map_x.at<float>(0, i) << ", " << map_y.at<float>(0, i)
                      << "): " << got << " vs cv::remap " << expected.at<float>(0, i);
    }
  }
  EXPECT_EQ(mismatches, 0);
}

TEST(RemapSampler, ZeroOutsideAndForNonFinite) {
  cv::Mat image(4, 4, CV_32FC1, cv::Scalar(2.f));
  const RemapSampler s;
  EXPECT_EQ(s.Sample(image, -1.5f, 1.f), 0.f);
  EXPECT_EQ(s.Sample(image, 4.0f, 1.f), 0.f);
  EXPECT_EQ(s.Sample(image, 1.f, std::nanf("")), 0.f);
  EXPECT_EQ(s.Sample(image, 1e30f, 1.f), 0.f);
  EXPECT_FLOAT_EQ(s.Sample(image, 1.5f, 2.25f), 2.f);
  // Half a pixel beyond the right border: half weight on a zero tap.
  EXPECT_FLOAT_EQ(s.Sample(image, 3.5f, 1.f), 1.f);
  EXPECT_FLOAT_EQ(s.Sample(image, -0.5f, -0.5f), 0.5f);
}

TEST(DepthScale, ExactRatiosAndCrops) {
  DepthScale s = ComputeDepthScale({640, 512}, {160, 128});
  EXPECT_DOUBLE_EQ(s.sx, 0.25);
  EXPECT_DOUBLE_EQ(s.sy, 0.25);
  EXPECT_FALSE(s.cropped);
  // DTU test set: 1600x1200 cropped to 1600x1184, then K/4 -> 400x296.
  s = ComputeDepthScale({1600, 1200}, {400, 296});
  EXPECT_DOUBLE_EQ(s.sx, 0.25);
  EXPECT_DOUBLE_EQ(s.sy, 0.25);
  EXPECT_TRUE(s.cropped);
  // T&T 1920x1080 cropped to 1056 rows.
  s = ComputeDepthScale({1920, 1080}, {480, 264});
  EXPECT_DOUBLE_EQ(s.sx, 0.25);
  EXPECT_DOUBLE_EQ(s.sy, 0.25);
  // A resize to unrelated sizes: exact per axis.
  s = ComputeDepthScale({1000, 750}, {336, 256});
  EXPECT_DOUBLE_EQ(s.sx, 336.0 / 1000.0);
  EXPECT_DOUBLE_EQ(s.sy, 256.0 / 750.0);
  EXPECT_FALSE(s.cropped);
  s = ComputeDepthScale({1600, 1200}, {400, 296}, 0.25);
  EXPECT_DOUBLE_EQ(s.sy, 0.25);
  EXPECT_TRUE(s.cropped);
  EXPECT_THROW(ComputeDepthScale({1600, 1200}, {400, 296}, 0.2), InvalidArgument);
  EXPECT_THROW(ComputeDepthScale({0, 1200}, {400, 296}), InvalidArgument);
  EXPECT_THROW(ComputeDepthScale({1600, 1200}, {400, 296}, -1.0), InvalidArgument);
}

TEST(PairGeometry, RoundTripIsIdentityOnExactDepths) {
  const testing::AnalyticScene scene;
  const io::MvsCamera a = testing::LookAtCamera({0.3, -0.2, -5}, {0, 0, 0}, 200, 80, 60);
  const io::MvsCamera b = testing::LookAtCamera({-0.8, 0.4, -4.8}, {0, 0, 0}, 210, 82, 58);
  const PairGeometry g = ComputePairGeometry(a, b);
  const BackProjection back_a = ComputeBackProjection(a);
  const BackProjection back_b = ComputeBackProjection(b);
  const Eigen::Vector3d x(0.1, 0.2, -0.9);
  // Project x into both cameras directly.
  auto project = [](const io::MvsCamera& c, const Eigen::Vector3d& p) {
    const Eigen::Vector3d q = c.K * (c.cam_from_world.topLeftCorner<3, 3>() * p +
                                     c.cam_from_world.topRightCorner<3, 1>());
    return q;
  };
  const Eigen::Vector3d qa = project(a, x), qb = project(b, x);
  const Eigen::Vector3d pa(qa.x() / qa.z(), qa.y() / qa.z(), 1.0);
  const Eigen::Vector3d in_b = qa.z() * (g.src_from_ref_pixel * pa) + g.src_from_ref_offset;
  EXPECT_NEAR(in_b.x() / in_b.z(), qb.x() / qb.z(), 1e-9);
  EXPECT_NEAR(in_b.y() / in_b.z(), qb.y() / qb.z(), 1e-9);
  EXPECT_NEAR(in_b.z(), qb.z(), 1e-9);
  const Eigen::Vector3d pb(qb.x() / qb.z(), qb.y() / qb.z(), 1.0);
  const Eigen::Vector3d back = qb.z() * (g.ref_from_src_pixel * pb) + g.ref_from_src_offset;
  EXPECT_NEAR(back.x() / back.z(), pa.x(), 1e-9);
  EXPECT_NEAR(back.z(), qa.z(), 1e-9);
  const Eigen::Vector3d wa = qa.z() * (back_a.world_from_pixel * pa) + back_a.world_offset;
  const Eigen::Vector3d wb = qb.z() * (back_b.world_from_pixel * pb) + back_b.world_offset;
  EXPECT_LT((wa - x).norm(), 1e-9);
  EXPECT_LT((wb - x).norm(), 1e-9);
  io::MvsCamera singular = a;
  singular.K.setZero();
  EXPECT_THROW(ComputePairGeometry(singular, b), InvalidArgument);
}

}  // namespace
}  // namespace m3vs::fusion
