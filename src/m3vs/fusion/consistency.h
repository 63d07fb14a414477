// Building blocks of depth-map fusion: the depth-grid scale, bilinear sampling exactly as
// cv::remap(INTER_LINEAR, BORDER_CONSTANT 0), and the precomputed reference/source geometry of
// the ref -> src -> ref consistency check (docs/fusion-and-evaluation.md).
#pragma once

#include <opencv2/core/mat.hpp>

#include <Eigen/Core>
#include <cmath>
#if defined(__SSE2__)
#include <xmmintrin.h>
#endif
#include <cstdint>
#include <string>

#include "m3vs/io/mvsnet_cam.h"

namespace m3vs::fusion {

// How depth-map pixels relate to image pixels: image pixel = (u / sx, v / sy) for depth pixel
// (u, v), and K_depth = diag(sx, sy, 1) * K_image (integer coordinates are pixel centres; no
// half-pixel shift, as in MVSNet's K/4).
struct DepthScale {
  double sx = 1.0;
  double sy = 1.0;
  bool cropped = false;  // the depth grid covers only the top-left part of the scaled image
};

// Chooses the scale for a depth map of `depth_size` whose camera K refers to `image_size`: the
// guess for depth maps without their own camera (DEPTHS/cams/, io::DepthsLayout). The camera at
// depth-map resolution is then camera.Scaled(sx, sy).
//   forced_scale > 0: sx = sy = forced_scale (the depth grid is the top-left crop of the image
//     scaled by it; MVSNet crops DTU's 1600x1200 to 1600x1184 before K/4).
//   forced_scale == 0 (auto): if W_img/W_d and H_img/H_d are equal, that ratio, exactly per
//     axis; otherwise, if one axis ratio is an integer f and the other axis of the depth map fits
//     into image/f (a bottom or right crop of less than 10% of the image, e.g. DTU 1200 -> 1184
//     -> 296 rows or T&T 1080 -> 1056 -> 264), sx = sy = 1/f with cropped = true; otherwise the
//     exact per-axis ratios W_d/W_img and H_d/H_img.
// Throws InvalidArgument for empty sizes, a negative scale, or a forced scale whose depth grid
// does not fit into the image.
DepthScale ComputeDepthScale(const cv::Size& image_size,
                             const cv::Size& depth_size,
                             double forced_scale = 0.0);

// A borrowed CV_32FC1 image: pointer, size and row stride in floats.
struct FloatImageView {
  const float* data = nullptr;
  int width = 0, height = 0;
  size_t step = 0;  // floats per row

  FloatImageView() = default;
  explicit FloatImageView(const cv::Mat& m)
      : data(m.ptr<float>()), width(m.cols), height(m.rows), step(m.step1()) {}
};

// Round to nearest, ties to even (cvRound / saturate_cast<int>(float)).
inline int RoundToInt(float x) {
#if defined(__SSE2__)
  return _mm_cvt_ss2si(_mm_set_ss(x));
#else
  return static_cast<int>(std::nearbyint(x));
#endif
}

// Bilinear sample of a CV_32FC1 image at (x, y) with exactly the arithmetic of
// cv::remap(src, map_x, map_y, INTER_LINEAR, BORDER_CONSTANT, 0) for float maps: the coordinates
// are rounded to 1/32 pixel (round half to even), the weights come from the same float table, the
// four taps are combined in the same order, and taps outside the image read 0 (so a sample
// within one pixel outside the border is a partial blend with zeros). Non-finite or huge
// coordinates give 0.
class RemapSampler {
 public:
  RemapSampler();
  // `image` must be CV_32FC1.
  float Sample(const cv::Mat& image, float x, float y) const {
    return Sample(FloatImageView(image), x, y);
  }
  float Sample(const FloatImageView& image, float x, float y) const {
    if (!(std::fabs(x) < 1e6f) || !(std::fabs(y) < 1e6f)) return 0.f;
    const int qx = RoundToInt(x * 32.f);
    const int qy = RoundToInt(y * 32.f);
    const int x0 = qx >> 5, y0 = qy >> 5;  // arithmetic shift = floor for negatives
    const int w = image.width, h = image.height;
    if (x0 >= w || x0 + 1 < 0 || y0 >= h || y0 + 1 < 0) return 0.f;
    const float* tab = table_ + 4 * ((qy & 31) * 32 + (qx & 31));
    const size_t step = image.step;
    const float* base = image.data;
    if (x0 >= 0 && y0 >= 0 && x0 + 1 < w && y0 + 1 < h) {
      const float* p = base + static_cast<size_t>(y0) * step + x0;
      return p[0] * tab[0] + p[1] * tab[1] + p[step] * tab[2] + p[step + 1] * tab[3];
    }
    auto at = [&](int xx, int yy) {
      return (xx >= 0 && yy >= 0 && xx < w && yy < h) ? base[static_cast<size_t>(yy) * step + xx]
                                                      : 0.f;
    };
    return at(x0, y0) * tab[0] + at(x0 + 1, y0) * tab[1] + at(x0, y0 + 1) * tab[2] +
           at(x0 + 1, y0 + 1) * tab[3];
  }

 private:
  float table_[32 * 32 * 4];
};

// The affine maps of one (reference, source) pair at depth-map resolution, for reference pixel
// (u, v) with depth d:
//   source pixel (homogeneous)   q = d * (src_from_ref_pixel * [u v 1]) + src_from_ref_offset
//   reprojected (homogeneous)    p = d_s * (ref_from_src_pixel * [x_s y_s 1]) + ref_from_src_offset
// where p.z is the reprojected depth d' in the reference camera.
struct PairGeometry {
  Eigen::Matrix3d src_from_ref_pixel;   // K_s * R_sr * K_r^-1
  Eigen::Vector3d src_from_ref_offset;  // K_s * t_sr
  Eigen::Matrix3d ref_from_src_pixel;   // K_r * R_rs * K_s^-1
  Eigen::Vector3d ref_from_src_offset;  // K_r * t_rs
};

// `ref` and `src` are at depth-map resolution. Throws InvalidArgument for singular K or E.
PairGeometry ComputePairGeometry(const io::MvsCamera& ref, const io::MvsCamera& src);

// Dynamic consistency ("dypcd"). Level n accepts a source when dist2 < level_dist2[n] and
// rel < level_rel[n] (n * base, squared for the distance); levels are nested, so a source is
// described by the smallest level it passes. Returns that level in [min_level, max_level], or
// 0 when it fails even max_level.
inline int MinimalPassingLevel(double dist2,
                               double rel,
                               const double* level_dist2,
                               const double* level_rel,
                               int min_level,
                               int max_level) {
  for (int n = min_level; n <= max_level; ++n) {
    if (dist2 < level_dist2[n] && rel < level_rel[n]) return n;
  }
  return 0;
}

// `level_count[n]` = number of sources whose minimal passing level is n. The pixel is consistent
// iff for some n in [min_level, top_level] at least n sources pass level n, where
// top_level = min(#sources, max_level) (D2HC-RMVSNet fusion.py).
inline bool DynamicConsistent(const int* level_count, int min_level, int top_level) {
  int passing = 0;
  for (int n = min_level; n <= top_level; ++n) {
    passing += level_count[n];
    if (passing >= n) return true;
  }
  return false;
}

// World point of reference pixel (u, v) with depth d: world = d * (M * [u v 1]) + offset.
// With W = E^-1 (the full 4x4 inverse, = [R^T | -R^T t] for a rigid E).
struct BackProjection {
  Eigen::Matrix3d world_from_pixel;         // W[0:3, 0:3] * K^-1
  Eigen::Vector3d world_offset;             // W[0:3, 3]
  Eigen::Matrix3d world_from_cam_rotation;  // W[0:3, 0:3] (rotates camera-frame normals)
};
BackProjection ComputeBackProjection(const io::MvsCamera& camera);

}  // namespace m3vs::fusion
