// Differentiable warping of source views into the reference view (MVSNet homography warping and
// the per-depth-map inverse warp used by the losses).
//
// Sampling is bilinear with zero padding and align_corners = true: pixel x of a W-wide map is at
// normalised coordinate x / ((W - 1) / 2) - 1, the release's convention (PyTorch 1.0.1 semantics;
// docs/model.md).
#pragma once

#include <ATen/core/Tensor.h>

#include "m3vs/geometry/projection.h"

namespace m3vs::geometry {

// Warps a source feature map onto D fronto-parallel planes of the reference camera.
//   src_feature        (B, C, Hs, Ws) float
//   src_intrinsics     (B, 3, 3) at the feature resolution
//   src_cam_from_world (B, 4, 4) world-to-camera
//   ref_intrinsics     (B, 3, 3) at the feature resolution
//   ref_cam_from_world (B, 4, 4)
//   depth_values       (B, D) plane depths in the reference camera
//   ref_window         the reference pixels to produce (default: the whole Hs x Ws grid)
// Returns (B, C, D, h, w) with (h, w) the window's size; element [b, c, d, y, x] is the source
// feature sampled where reference pixel (x0 + x, y0 + y) at depth depth_values[b, d] projects.
// Samples outside the source, or behind its camera, are 0. The sampling grid is computed without
// gradient (as in the release); gradients flow to src_feature only.
at::Tensor HomographyWarp(const at::Tensor& src_feature,
                          const at::Tensor& src_intrinsics,
                          const at::Tensor& src_cam_from_world,
                          const at::Tensor& ref_intrinsics,
                          const at::Tensor& ref_cam_from_world,
                          const at::Tensor& depth_values,
                          const PixelWindow& ref_window = {});

// The source pixels that a reference depth map sees, for inverse warping in the losses.
struct DepthWarp {
  at::Tensor pixels;  // (B, H, W, 2) depth's dtype: source pixel coordinates (x, y); clamped to
                      // [-2, Ws + 1] x [-2, Hs + 1], and to the source itself where valid
  at::Tensor grid;    // (B, H, W, 2): the same, normalised for grid_sample (align_corners)
  at::Tensor valid;   // (B, H, W) bool: depth > min_depth, source z > min_depth, and inside
                      // [0, Ws-1]x[0, Hs-1] (1e-3 px of tolerance), so that bilinear sampling
                      // reads only real source pixels
};

// Projects every reference pixel (u, v) with its depth into the source camera:
//   p_src ~ K_src * (src_from_ref * [depth * K_ref^-1 (u, v, 1); 1])[0:3].
//   depth (B, H, W); ref_intrinsics, src_intrinsics (B, 3, 3) at the depth map's and the
//   source's resolution; src_from_ref (B, 4, 4) camera to camera (RelativeTransform);
//   src_height/src_width: the source map's size (for `grid` and `valid`).
// The pixel transform K_src R K_ref^-1, K_src t is formed in double, then cast to depth's dtype.
// Differentiable in depth (pixels and grid; `valid` carries no gradient).
DepthWarp WarpByDepth(const at::Tensor& depth,
                      const at::Tensor& ref_intrinsics,
                      const at::Tensor& src_intrinsics,
                      const at::Tensor& src_from_ref,
                      int64_t src_height,
                      int64_t src_width,
                      double min_depth = kMinDepth);

// Normalises pixel coordinates (..., 2) of a (height, width) map for grid_sample with
// align_corners = true.
at::Tensor NormalizePixels(const at::Tensor& pixels, int64_t height, int64_t width);

// What SampleBilinear reads outside the source: zeros, or the nearest border pixel.
enum class Padding { kZeros, kBorder };

// Bilinear sampling with align_corners = true (grid cast to src's dtype).
//   src (B, C, Hs, Ws), grid (B, H, W, 2) normalised -> (B, C, H, W).
at::Tensor SampleBilinear(const at::Tensor& src,
                          const at::Tensor& grid,
                          Padding padding = Padding::kZeros);

}  // namespace m3vs::geometry
