#include "m3vs/data/transforms.h"

#include <gtest/gtest.h>
#include <opencv2/core.hpp>

#include "m3vs/util/errors.h"

#include "tests/testing.h"

namespace m3vs::data {
namespace {

Eigen::Matrix3d DtuK() {
  Eigen::Matrix3d K;
  K << 2892.33, 0, 823.205, 0, 2883.18, 619.071, 0, 0, 1;
  return K;
}

TEST(Transforms, DtuTestBottomCropKeepsK) {
  ResolutionOptions options;
  options.bottom_crop = 16;
  const ViewTransform t = PlanViewTransform(1600, 1200, options);
  EXPECT_EQ(t.width, 1600);
  EXPECT_EQ(t.height, 1184);
  EXPECT_EQ(t.x0, 0);
  EXPECT_EQ(t.y0, 0);
  EXPECT_EQ(TransformIntrinsics(DtuK(), t), DtuK());
  cv::Mat image(1200, 1600, CV_8UC3);
  cv::randu(image, 0, 255);
  const cv::Mat out = TransformImage(image, t);
  ASSERT_EQ(out.rows, 1184);
  EXPECT_EQ(cv::norm(out, image.rowRange(0, 1184), cv::NORM_INF), 0.0);  // the top rows
}

TEST(Transforms, MaxSizeScalesKExactlyPerAxis) {
  ResolutionOptions options;
  options.max_width = 1152;
  options.max_height = 864;
  const ViewTransform t = PlanViewTransform(1600, 1200, options);  // s = 0.72, 1152x864
  EXPECT_EQ(t.width, 1152);
  EXPECT_EQ(t.height, 864);
  EXPECT_DOUBLE_EQ(t.sx, 0.72);
  EXPECT_DOUBLE_EQ(t.sy, 0.72);
  const Eigen::Matrix3d K = TransformIntrinsics(DtuK(), t);
  EXPECT_DOUBLE_EQ(K(0, 0), 2892.33 * 0.72);
  EXPECT_DOUBLE_EQ(K(1, 1), 2883.18 * 0.72);
  EXPECT_DOUBLE_EQ(K(0, 2), 823.205 * 0.72);
  EXPECT_DOUBLE_EQ(K(1, 2), 619.071 * 0.72);
  EXPECT_EQ(K(2, 2), 1.0);
  // Never upscales.
  const ViewTransform same = PlanViewTransform(640, 512, options);
  EXPECT_TRUE(same.IsIdentity()) << same.ToString();
}

TEST(Transforms, CropToMultipleOf32ShiftsThePrincipalPoint) {
  const ViewTransform t = PlanViewTransform(1920, 1080, {});  // T&T: 1080 -> 1056
  EXPECT_EQ(t.width, 1920);
  EXPECT_EQ(t.height, 1056);
  EXPECT_EQ(t.x0, 0);
  EXPECT_EQ(t.y0, 12);
  Eigen::Matrix3d K;
  K << 1165.71, 0, 962.81, 0, 1165.71, 541.723, 0, 0, 1;
  const Eigen::Matrix3d Kc = TransformIntrinsics(K, t);
  EXPECT_DOUBLE_EQ(Kc(1, 2), 541.723 - 12);
  EXPECT_DOUBLE_EQ(Kc(0, 2), 962.81);
  // Odd leftover: start = ceil((old - new) / 2).
  const ViewTransform odd = PlanViewTransform(100, 70, {});
  EXPECT_EQ(odd.width, 96);
  EXPECT_EQ(odd.height, 64);
  EXPECT_EQ(odd.x0, 2);
  EXPECT_EQ(odd.y0, 3);
  cv::Mat image(70, 100, CV_8UC3);
  cv::randu(image, 0, 255);
  const cv::Mat out = TransformImage(image, odd);
  EXPECT_EQ(out.at<cv::Vec3b>(0, 0), image.at<cv::Vec3b>(3, 2));
  EXPECT_EQ(out.at<cv::Vec3b>(63, 95), image.at<cv::Vec3b>(66, 97));
}

TEST(Transforms, ProjectionsFollowThePixelMap) {
  // A point projecting to source pixel (u, v) projects with the new K to (sx u - x0, sy v - y0).
  ResolutionOptions options;
  options.max_width = 400;
  const ViewTransform t = PlanViewTransform(1000, 750, options);  // 400x300 -> crop 384x288
  EXPECT_EQ(t.resized_width, 400);
  EXPECT_EQ(t.resized_height, 300);
  EXPECT_EQ(t.x0, 8);
  EXPECT_EQ(t.y0, 6);
  Eigen::Matrix3d K;
  K << 800, 0, 480, 0, 790, 390, 0, 0, 1;
  const Eigen::Vector3d X(0.3, -0.2, 4.0);
  const Eigen::Vector3d p = K * X, q = TransformIntrinsics(K, t) * X;
  EXPECT_NEAR(q.x() / q.z(), t.sx * p.x() / p.z() - t.x0, 1e-9);
  EXPECT_NEAR(q.y() / q.z(), t.sy * p.y() / p.z() - t.y0, 1e-9);
}

TEST(Transforms, CropWindowAtARelativePosition) {
  ResolutionOptions o;
  o.crop_width = 70;   // -> 64 (multiple of 32)
  o.crop_height = 40;  // -> 32
  o.crop_u = 0.0;
  o.crop_v = 1.0;
  const ViewTransform t = PlanViewTransform(100, 70, o);
  EXPECT_EQ(t.width, 64);
  EXPECT_EQ(t.height, 32);
  EXPECT_EQ(t.x0, 0);
  EXPECT_EQ(t.y0, 70 - 32);
  o.crop_u = 0.5;
  EXPECT_EQ(PlanViewTransform(100, 70, o).x0, 18);
  o.crop_width = 1000;  // larger than the image: the whole (multiple-of-32) width
  EXPECT_EQ(PlanViewTransform(100, 70, o).width, 96);
  cv::Mat image(70, 100, CV_8UC3);
  cv::randu(image, 0, 255);
  const cv::Mat out = TransformImage(image, t);
  EXPECT_EQ(out.at<cv::Vec3b>(5, 7), image.at<cv::Vec3b>(5 + 38, 7));
  o.crop_u = 1.5;
  EXPECT_THROW(o.Check(), InvalidArgument);
}

TEST(Transforms, DepthResamplingIsExactNearestNeighbour) {
  // DTU training: a 160x128 depth for a 640x512 image; no transform -> the same map at 1/4.
  cv::Mat depth(128, 160, CV_32FC1);
  cv::randu(depth, 400.0f, 900.0f);
  const ViewTransform id = PlanViewTransform(640, 512, {});
  const cv::Mat same = TransformDepth(depth, id, 4);
  ASSERT_EQ(same.size(), depth.size());
  EXPECT_EQ(cv::norm(same, depth, cv::NORM_INF), 0.0);
  // Image-resolution depth with a crop: out(v, u) = depth(4 v + y0, 4 u + x0).
  cv::Mat full(70, 100, CV_32FC1);
  cv::randu(full, 1.0f, 2.0f);
  const ViewTransform odd = PlanViewTransform(100, 70, {});
  const cv::Mat d = TransformDepth(full, odd, 4);
  ASSERT_EQ(d.rows, 16);
  ASSERT_EQ(d.cols, 24);
  for (int v = 0; v < 16; ++v) {
    for (int u = 0; u < 24; ++u) {
      ASSERT_EQ(d.at<float>(v, u), full.at<float>(4 * v + 3, 4 * u + 2)) << v << "," << u;
    }
  }
  // With a 0.5 resize: source pixel 2 * (4 u + x0).
  ResolutionOptions half;
  half.max_width = 50;
  const ViewTransform h = PlanViewTransform(100, 70, half);  // 50x35 -> 32x32 at (9, 2)
  EXPECT_EQ(h.x0, 9);
  EXPECT_EQ(h.y0, 2);
  const cv::Mat dh = TransformDepth(full, h, 4);
  EXPECT_EQ(dh.at<float>(1, 2), full.at<float>(2 * (4 + 2), 2 * (8 + 9)));
}

TEST(Transforms, TensorConversions) {
  cv::Mat image(2, 3, CV_8UC3, cv::Scalar(10, 20, 255));
  const at::Tensor t = ImageToTensor(image);
  ASSERT_EQ(t.sizes(), (at::IntArrayRef{3, 2, 3}));
  EXPECT_EQ(t.scalar_type(), at::kFloat);
  EXPECT_FLOAT_EQ(t[0][1][2].item<float>(), 10.0f / 255.0f);
  EXPECT_FLOAT_EQ(t[2][0][0].item<float>(), 1.0f);
  cv::Mat gray16(2, 2, CV_16UC1, cv::Scalar(65535));
  EXPECT_FLOAT_EQ(ImageToTensor(gray16)[1][1][1].item<float>(), 1.0f);
  Eigen::Matrix4d E = Eigen::Matrix4d::Identity();
  E(0, 3) = 5.0;
  E(2, 1) = -1.5;
  const at::Tensor e = MatrixToTensor(E);
  EXPECT_EQ(e[0][3].item<float>(), 5.0f);
  EXPECT_EQ(e[2][1].item<float>(), -1.5f);
}

TEST(Transforms, ImpossiblePlansAreInvalidArguments) {
  EXPECT_THROW(PlanViewTransform(20, 20, {}), InvalidArgument);  // no 32x32 crop
  ResolutionOptions crop;
  crop.bottom_crop = 100;
  EXPECT_THROW(PlanViewTransform(64, 64, crop), InvalidArgument);
  const ViewTransform t = PlanViewTransform(64, 64, {});
  EXPECT_THROW(TransformImage(cv::Mat(32, 32, CV_8UC3), t), InvalidArgument);
  ResolutionOptions bad;
  bad.multiple = 0;
  EXPECT_THROW(bad.Check(), InvalidArgument);
}

}  // namespace
}  // namespace m3vs::data
