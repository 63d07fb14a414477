// The loss's layer over geometry's inverse warp (geometry::WarpByDepth, conventions in
// docs/formats.md): sampling of source maps at the warped pixels with the CPU fast path, and the
// aligned resampling of the depth map to a VGG layer's grid (docs/loss.md).
#pragma once

#include <ATen/core/Tensor.h>

#include "m3vs/geometry/homography_warp.h"

namespace m3vs::loss {

// Bilinear samples of `source` (B, C, hs, ws) at warp.pixels (B, h, w, 2), zeros outside:
// -> (B, C, h, w). Differentiable in `source` and in the pixels. A float CPU source that needs no
// gradient (the loss's images and VGG16 features) goes to SampleAtPixelsCpu (pixel_sampler.h),
// anything else to geometry::SampleBilinear (on a grid of the loss's own rounding, not warp.grid).
at::Tensor SampleWarped(const at::Tensor& source, const geometry::DepthWarp& warp);

// Bilinear resampling of a map (B, C, h, w) to (B, C, out_h, out_w) where output pixel (i, j)
// takes the value at input position (i * step, j * step), clamped to the border. step = 1/2 for
// upsampling by 2 under the integer-pixel-centre convention (K scaled by 2), 2 for the 1/2 size.
at::Tensor ResampleAligned(const at::Tensor& map, int64_t out_h, int64_t out_w, double step);

}  // namespace m3vs::loss
