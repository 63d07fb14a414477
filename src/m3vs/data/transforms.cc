#include "m3vs/data/transforms.h"

#include <ATen/Functions.h>
#include <opencv2/imgproc.hpp>

#include <algorithm>
#include <cmath>
#include <sstream>

#include "m3vs/util/errors.h"

namespace m3vs::data {

void ResolutionOptions::Check() const {
  CheckArg(bottom_crop >= 0, "ResolutionOptions: bottom_crop must be >= 0");
  CheckArg(max_width >= 0 && max_height >= 0,
           "ResolutionOptions: max_width and max_height must be >= 0 (0 = no limit)");
  CheckArg(multiple >= 1, "ResolutionOptions: multiple must be >= 1");
  CheckArg(crop_width >= 0 && crop_height >= 0,
           "ResolutionOptions: crop_width and crop_height must be >= 0 (0 = no crop)");
  CheckArg(crop_u >= 0 && crop_u <= 1 && crop_v >= 0 && crop_v <= 1,
           "ResolutionOptions: crop_u and crop_v must lie in [0, 1]");
}

std::string ResolutionOptions::ToString() const {
  std::ostringstream ss;
  ss << "ResolutionOptions{bottom_crop=" << bottom_crop << ", max_width=" << max_width
     << ", max_height=" << max_height << ", multiple=" << multiple;
  if (crop_width > 0 || crop_height > 0) {
    ss << ", crop=" << crop_width << "x" << crop_height << " at (" << crop_u << ", " << crop_v
       << ")";
  }
  ss << "}";
  return ss.str();
}

bool ViewTransform::IsIdentity() const {
  return bottom_crop == 0 && width == src_width && height == src_height && x0 == 0 && y0 == 0 &&
         sx == 1.0 && sy == 1.0;
}

std::string ViewTransform::ToString() const {
  std::ostringstream ss;
  ss << src_width << "x" << src_height;
  if (bottom_crop) ss << " -bottom " << bottom_crop;
  ss << " -> resize " << resized_width << "x" << resized_height << " (sx " << sx << ", sy " << sy
     << ") -> crop at (" << x0 << ", " << y0 << ") " << width << "x" << height;
  return ss.str();
}

ViewTransform PlanViewTransform(int width, int height, const ResolutionOptions& options) {
  options.Check();
  CheckArg(width > 0 && height > 0, "PlanViewTransform: empty image");
  ViewTransform t;
  t.src_width = width;
  t.src_height = height;
  t.bottom_crop = options.bottom_crop;
  const int h = height - options.bottom_crop;
  CheckArg(h > 0,
           "PlanViewTransform: bottom_crop " + std::to_string(options.bottom_crop) +
               " removes the whole " + std::to_string(height) + "-row image");
  double s = 1.0;
  if (options.max_width > 0) s = std::min(s, static_cast<double>(options.max_width) / width);
  if (options.max_height > 0) s = std::min(s, static_cast<double>(options.max_height) / h);
  t.resized_width = s < 1.0 ? static_cast<int>(std::lround(width * s)) : width;
  t.resized_height = s < 1.0 ? static_cast<int>(std::lround(h * s)) : h;
  // Rounding may overshoot a limit by one pixel; clamp.
  if (options.max_width > 0) t.resized_width = std::min(t.resized_width, options.max_width);
  if (options.max_height > 0) t.resized_height = std::min(t.resized_height, options.max_height);
  t.sx = static_cast<double>(t.resized_width) / width;
  t.sy = static_cast<double>(t.resized_height) / h;
  const int max_w =
      options.crop_width > 0 ? std::min(options.crop_width, t.resized_width) : t.resized_width;
  const int max_h =
      options.crop_height > 0 ? std::min(options.crop_height, t.resized_height) : t.resized_height;
  t.width = max_w / options.multiple * options.multiple;
  t.height = max_h / options.multiple * options.multiple;
  CheckArg(t.width > 0 && t.height > 0,
           "PlanViewTransform: a " + std::to_string(t.resized_width) + "x" +
               std::to_string(t.resized_height) + " image has no multiple-of-" +
               std::to_string(options.multiple) + " crop");
  if (options.crop_width > 0 || options.crop_height > 0) {
    t.x0 = static_cast<int>(std::lround(options.crop_u * (t.resized_width - t.width)));
    t.y0 = static_cast<int>(std::lround(options.crop_v * (t.resized_height - t.height)));
  } else {
    t.x0 = (t.resized_width - t.width + 1) / 2;  // ceil((old - new) / 2)
    t.y0 = (t.resized_height - t.height + 1) / 2;
  }
  return t;
}

cv::Mat TransformImage(const cv::Mat& image, const ViewTransform& t) {
  CheckArg(image.cols == t.src_width && image.rows == t.src_height,
           "TransformImage: image is " + std::to_string(image.cols) + "x" +
               std::to_string(image.rows) + ", the plan is for " + std::to_string(t.src_width) +
               "x" + std::to_string(t.src_height));
  cv::Mat out = image.rowRange(0, t.src_height - t.bottom_crop);
  if (t.resized_width != out.cols || t.resized_height != out.rows) {
    cv::Mat resized;
    cv::resize(out, resized, cv::Size(t.resized_width, t.resized_height), 0, 0, cv::INTER_LINEAR);
    out = resized;
  }
  return out(cv::Rect(t.x0, t.y0, t.width, t.height)).clone();
}

Eigen::Matrix3d TransformIntrinsics(const Eigen::Matrix3d& K, const ViewTransform& t) {
  Eigen::Matrix3d out = K;
  out.row(0) *= t.sx;
  out.row(1) *= t.sy;
  out(0, 2) -= t.x0;
  out(1, 2) -= t.y0;
  return out;
}

cv::Mat TransformDepth(const cv::Mat& depth, const ViewTransform& t, int stride) {
  CheckArg(depth.type() == CV_32FC1, "TransformDepth: expected a CV_32FC1 depth map");
  CheckArg(stride >= 1, "TransformDepth: stride must be >= 1");
  const int out_w = t.width / stride, out_h = t.height / stride;
  cv::Mat out(out_h, out_w, CV_32FC1, cv::Scalar(0));
  const double rx = static_cast<double>(depth.cols) / t.src_width;
  const double ry = static_cast<double>(depth.rows) / t.src_height;
  for (int v = 0; v < out_h; ++v) {
    const long y = std::lround(ry * (stride * v + t.y0) / t.sy);
    if (y < 0 || y >= depth.rows) continue;
    const float* row = depth.ptr<float>(static_cast<int>(y));
    float* dst = out.ptr<float>(v);
    for (int u = 0; u < out_w; ++u) {
      const long x = std::lround(rx * (stride * u + t.x0) / t.sx);
      if (x >= 0 && x < depth.cols) dst[u] = row[x];
    }
  }
  return out;
}

at::Tensor ImageToTensor(const cv::Mat& image) {
  CheckArg(image.depth() == CV_8U || image.depth() == CV_16U,
           "ImageToTensor: expected an 8- or 16-bit image");
  CheckArg(image.channels() == 3 || image.channels() == 1,
           "ImageToTensor: expected 1 or 3 channels");
  cv::Mat f;
  image.convertTo(f,
                  CV_MAKETYPE(CV_32F, image.channels()),
                  image.depth() == CV_8U ? 1.0 / 255.0 : 1.0 / 65535.0);
  if (f.channels() == 1) cv::cvtColor(f, f, cv::COLOR_GRAY2RGB);
  if (!f.isContinuous()) f = f.clone();
  at::Tensor hwc = at::from_blob(f.data, {f.rows, f.cols, 3}, at::kFloat);
  return hwc.permute({2, 0, 1}).clone(at::MemoryFormat::Contiguous);  // (3, H, W), owns memory
}

at::Tensor DepthToTensor(const cv::Mat& depth) {
  CheckArg(depth.type() == CV_32FC1, "DepthToTensor: expected CV_32FC1");
  cv::Mat d = depth.isContinuous() ? depth : depth.clone();
  return at::from_blob(d.data, {d.rows, d.cols}, at::kFloat).clone();
}

at::Tensor MatrixToTensor(const Eigen::Matrix3d& m) {
  at::Tensor t = at::empty({3, 3}, at::kFloat);
  float* p = t.data_ptr<float>();
  for (int r = 0; r < 3; ++r) {
    for (int c = 0; c < 3; ++c) p[r * 3 + c] = static_cast<float>(m(r, c));
  }
  return t;
}

at::Tensor MatrixToTensor(const Eigen::Matrix4d& m) {
  at::Tensor t = at::empty({4, 4}, at::kFloat);
  float* p = t.data_ptr<float>();
  for (int r = 0; r < 4; ++r) {
    for (int c = 0; c < 4; ++c) p[r * 4 + c] = static_cast<float>(m(r, c));
  }
  return t;
}

}  // namespace m3vs::data
