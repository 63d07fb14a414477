#include "m3vs/fusion/consistency.h"

#include <Eigen/LU>
#include <cmath>

#include "m3vs/util/errors.h"

namespace m3vs::fusion {
namespace {

std::string SizeString(const cv::Size& s) {
  return std::to_string(s.width) + "x" + std::to_string(s.height);
}

// True when `ratio` is within 1e-9 of a positive integer.
bool IsInteger(double ratio, int* value) {
  const double r = std::round(ratio);
  if (r < 1.0 || std::fabs(ratio - r) > 1e-9 * r) return false;
  *value = static_cast<int>(r);
  return true;
}

Eigen::Matrix3d Inverse3(const Eigen::Matrix3d& m, const char* what) {
  const double det = m.determinant();
  CheckArg(std::isfinite(det) && std::fabs(det) > 1e-300,
           std::string("singular ") + what + " matrix");
  return m.inverse();
}

}  // namespace

DepthScale ComputeDepthScale(const cv::Size& image_size,
                             const cv::Size& depth_size,
                             double forced_scale) {
  CheckArg(image_size.width > 0 && image_size.height > 0,
           "image size must be positive, got " + SizeString(image_size));
  CheckArg(depth_size.width > 0 && depth_size.height > 0,
           "depth map size must be positive, got " + SizeString(depth_size));
  CheckArg(forced_scale >= 0.0 && std::isfinite(forced_scale),
           "depth scale must be >= 0 (0 = auto), got " + std::to_string(forced_scale));
  DepthScale scale;
  if (forced_scale > 0.0) {
    scale.sx = scale.sy = forced_scale;
    const double w = image_size.width * forced_scale, h = image_size.height * forced_scale;
    CheckArg(depth_size.width <= w + 1e-6 && depth_size.height <= h + 1e-6,
             "a " + SizeString(depth_size) + " depth map does not fit into the " +
                 SizeString(image_size) + " image scaled by " + std::to_string(forced_scale));
    scale.cropped = depth_size.width < w - 1.0 + 1e-6 || depth_size.height < h - 1.0 + 1e-6;
    return scale;
  }
  const double rx = static_cast<double>(image_size.width) / depth_size.width;
  const double ry = static_cast<double>(image_size.height) / depth_size.height;
  scale.sx = static_cast<double>(depth_size.width) / image_size.width;
  scale.sy = static_cast<double>(depth_size.height) / image_size.height;
  if (rx == ry) return scale;
  int f = 0;
  // One axis is an exact integer ratio; the other one is a small crop of the scaled image.
  auto crop_fits = [](int depth_len, int image_len, int factor) {
    const int full = image_len / factor;
    return depth_len <= full && depth_len >= 0.9 * full;
  };
  if (IsInteger(rx, &f) && crop_fits(depth_size.height, image_size.height, f)) {
    scale.sx = scale.sy = 1.0 / f;
    scale.cropped = true;
  } else if (IsInteger(ry, &f) && crop_fits(depth_size.width, image_size.width, f)) {
    scale.sx = scale.sy = 1.0 / f;
    scale.cropped = true;
  }
  return scale;
}

RemapSampler::RemapSampler() {
  // OpenCV initInterTab1D/initInterTab2D for INTER_LINEAR, float tables.
  for (int iy = 0; iy < 32; ++iy) {
    const float ay = static_cast<float>(iy) / 32.f;
    const float wy[2] = {1.f - ay, ay};
    for (int ix = 0; ix < 32; ++ix) {
      const float ax = static_cast<float>(ix) / 32.f;
      const float wx[2] = {1.f - ax, ax};
      float* t = table_ + 4 * (iy * 32 + ix);
      t[0] = wy[0] * wx[0];
      t[1] = wy[0] * wx[1];
      t[2] = wy[1] * wx[0];
      t[3] = wy[1] * wx[1];
    }
  }
}

PairGeometry ComputePairGeometry(const io::MvsCamera& ref, const io::MvsCamera& src) {
  const Eigen::Matrix3d k_ref_inv = Inverse3(ref.K, "reference intrinsic");
  const Eigen::Matrix3d k_src_inv = Inverse3(src.K, "source intrinsic");
  const double det_r = ref.cam_from_world.determinant();
  const double det_s = src.cam_from_world.determinant();
  CheckArg(std::isfinite(det_r) && std::fabs(det_r) > 1e-300, "singular reference extrinsic");
  CheckArg(std::isfinite(det_s) && std::fabs(det_s) > 1e-300, "singular source extrinsic");
  // Like MVSNet_pytorch: E_s * E_r^-1 with full 4x4 inverses (E need not be exactly rigid).
  const Eigen::Matrix4d src_from_ref = src.cam_from_world * ref.cam_from_world.inverse();
  const Eigen::Matrix4d ref_from_src = ref.cam_from_world * src.cam_from_world.inverse();
  PairGeometry g;
  g.src_from_ref_pixel = src.K * src_from_ref.topLeftCorner<3, 3>() * k_ref_inv;
  g.src_from_ref_offset = src.K * src_from_ref.topRightCorner<3, 1>();
  g.ref_from_src_pixel = ref.K * ref_from_src.topLeftCorner<3, 3>() * k_src_inv;
  g.ref_from_src_offset = ref.K * ref_from_src.topRightCorner<3, 1>();
  return g;
}

BackProjection ComputeBackProjection(const io::MvsCamera& camera) {
  const Eigen::Matrix3d k_inv = Inverse3(camera.K, "intrinsic");
  const double det = camera.cam_from_world.determinant();
  CheckArg(std::isfinite(det) && std::fabs(det) > 1e-300, "singular extrinsic");
  const Eigen::Matrix4d world_from_cam = camera.cam_from_world.inverse();
  BackProjection b;
  b.world_from_pixel = world_from_cam.topLeftCorner<3, 3>() * k_inv;
  b.world_offset = world_from_cam.topRightCorner<3, 1>();
  b.world_from_cam_rotation = world_from_cam.topLeftCorner<3, 3>();
  return b;
}

}  // namespace m3vs::fusion
