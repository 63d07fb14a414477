// Resolution handling for MVS views: bottom crop, downscale to a maximum size, centre crop to
// multiples of 32, with the exact matching intrinsics and GT-depth resampling.
//
// Pixel convention (MVSNet family): integer coordinates are pixel centres; scaling multiplies
// fx, cx by sx and fy, cy by sy (no half-pixel term); cropping subtracts the offsets
// (cx -= x0, cy -= y0). A source pixel (u, v) maps to (sx * u - x0, sy * v - y0).
#pragma once

#include <ATen/ATen.h>
#include <opencv2/core/mat.hpp>

#include <Eigen/Core>
#include <string>

namespace m3vs::data {

struct ResolutionOptions {
  // Rows removed from the bottom first; K is unchanged (DTU test set: 16, 1200 -> 1184 rows).
  int bottom_crop = 0;
  // Maximum size after resizing (0 = no limit). The image is downscaled uniformly by
  // s = min(1, max_width / W, max_height / H); the new size is round(W s) x round(H s), and K is
  // scaled by the exact per-axis ratios sx = W' / W, sy = H' / H. Never upscales.
  int max_width = 0;
  int max_height = 0;
  // Then a centre crop to multiples of this (start = ceil((old - new) / 2), as MVSNet's
  // crop_mvs_input); 1 = no crop. The network needs multiples of 32 (four stride-2 stages + 1/4).
  int multiple = 32;
  // Optional crop window of at most crop_width x crop_height pixels of the resized image (0 = the
  // whole image), also rounded down to `multiple`, placed at the relative position (crop_u, crop_v)
  // in [0, 1] of the free range (0.5 = centred; 0 = left/top). Training on crops keeps the
  // images' own pixel scale (real photographs, data.crop_*).
  int crop_width = 0;
  int crop_height = 0;
  double crop_u = 0.5;
  double crop_v = 0.5;

  void Check() const;
  std::string ToString() const;
};

// The plan for one view size (see PlanViewTransform).
struct ViewTransform {
  int src_width = 0, src_height = 0;  // the input image
  int bottom_crop = 0;                // rows removed from the bottom of the input
  int resized_width = 0, resized_height = 0;
  double sx = 1.0, sy = 1.0;  // resized / (bottom-cropped) input, per axis
  int x0 = 0, y0 = 0;         // crop offset in the resized image
  int width = 0, height = 0;  // the output image

  bool IsIdentity() const;
  std::string ToString() const;
};

// Throws InvalidArgument when nothing would remain (e.g. smaller than `multiple`).
ViewTransform PlanViewTransform(int width, int height, const ResolutionOptions& options);

// The image after bottom crop, resize (bilinear, cv::INTER_LINEAR as cv2.resize in MVSNet's
// test.py) and crop. Same type as the input; throws InvalidArgument if its size is not the plan's
// source size.
cv::Mat TransformImage(const cv::Mat& image, const ViewTransform& t);
// K for the output image: rows 0 and 1 scaled by sx and sy, then cx -= x0, cy -= y0.
Eigen::Matrix3d TransformIntrinsics(const Eigen::Matrix3d& K, const ViewTransform& t);
// GT depth (CV_32FC1) covering the source image at any resolution (dw x dh; a source pixel u
// maps to depth pixel u * dw / src_width), resampled by nearest neighbour (never mixing depths
// across edges) onto the 1/stride grid of the output image: out(v, u) = depth at the source pixel
// of output pixel (stride u, stride v). Output (height / stride, width / stride) CV_32FC1;
// samples outside the depth map are 0 (invalid).
cv::Mat TransformDepth(const cv::Mat& depth, const ViewTransform& t, int stride);

// (3, H, W) float32 in [0, 1] from an RGB (or gray, replicated) CV_8U or CV_16U image.
at::Tensor ImageToTensor(const cv::Mat& image);
// (H, W) float32 from a CV_32FC1 map (copied).
at::Tensor DepthToTensor(const cv::Mat& depth);
// 3x3 / 4x4 float32 tensors from Eigen matrices (row-major).
at::Tensor MatrixToTensor(const Eigen::Matrix3d& m);
at::Tensor MatrixToTensor(const Eigen::Matrix4d& m);

}  // namespace m3vs::data
