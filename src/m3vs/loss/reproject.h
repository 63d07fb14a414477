// Inverse warping for the loss: reference pixels -> source pixels through the reference depth,
// and bilinear sampling of source maps at those positions. A small private helper of loss/
// (geometry/ has the general versions); it follows the MVSNet conventions of
// docs/formats.md: integer pixel coordinates are pixel centres,
// extrinsics are world->camera, depth is camera z, sampling is bilinear at exact array positions
// (grid_sample align_corners=true) with zeros outside.
#pragma once

#include <ATen/core/Tensor.h>

namespace m3vs::loss {

// K with rows 0 and 1 multiplied by `scale` (no half-pixel term). intrinsics (..., 3, 3).
at::Tensor ScaleIntrinsics(const at::Tensor& intrinsics, double scale);

// src_from_ref = E_src * E_ref^-1 for world->camera extrinsics (B, 4, 4) -> (B, 4, 4).
at::Tensor SourceFromReference(const at::Tensor& ref_extrinsics, const at::Tensor& src_extrinsics);

struct Reprojection {
  at::Tensor x;      // (B, h, w) float, source pixel column of each reference pixel
  at::Tensor y;      // (B, h, w) float, source pixel row
  at::Tensor valid;  // (B, h, w) bool: depth > min_depth, source z > min_depth, and (x, y) inside
                     // [0, w_src - 1] x [0, h_src - 1], so that bilinear sampling never reads
                     // outside the source map
};

// Projects every pixel (u, v) of the reference grid through its depth into the source grid:
//   p_src ~ K_src * (src_from_ref * [depth * K_ref^-1 (u, v, 1); 1])[0:3].
//   depth (B, h, w); ref_intrinsics, src_intrinsics (B, 3, 3) at the grids' resolution;
//   src_from_ref (B, 4, 4). Differentiable in depth (x, y carry gradients; `valid` does not).
Reprojection ProjectToSource(const at::Tensor& depth,
                             const at::Tensor& ref_intrinsics,
                             const at::Tensor& src_intrinsics,
                             const at::Tensor& src_from_ref,
                             int64_t src_height,
                             int64_t src_width,
                             double min_depth);

// Bilinear samples of `source` (B, C, hs, ws) at pixel positions x, y (B, h, w), zeros outside:
// -> (B, C, h, w). Differentiable in `source` and in x, y. A float CPU source that needs no
// gradient (the loss's images and VGG16 features) goes to SampleAtPixelsCpu (pixel_sampler.h),
// anything else to grid_sample.
at::Tensor SampleAtPixels(const at::Tensor& source, const at::Tensor& x, const at::Tensor& y);

// Bilinear resampling of a map (B, C, h, w) to (B, C, out_h, out_w) where output pixel (i, j)
// takes the value at input position (i * step, j * step), clamped to the border. step = 1/2 for
// upsampling by 2 under the integer-pixel-centre convention (K scaled by 2), 2 for the 1/2 size.
at::Tensor ResampleAligned(const at::Tensor& map, int64_t out_h, int64_t out_w, double step);

}  // namespace m3vs::loss
