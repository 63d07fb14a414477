// Bilinear sampling of a source map at pixel positions, for the loss's warps: the same values as
// grid_sample (bilinear, zeros outside, align_corners = true) at the positions x, y themselves,
// and its gradient in x and y. The source is read channels-last, so each tap is one run of C
// values; ATen's CPU grid_sampler reads the C planes one by one (10 ms for 2x128x64x80 here).
#pragma once

#include <ATen/core/Tensor.h>

namespace m3vs::loss {

// True when SampleAtPixelsCpu takes `source`: a float32 or float64 CPU tensor that needs no
// gradient (the loss's images and VGG16 features are constants; only the positions, through the
// depth, are differentiated).
bool PixelSamplerSupports(const at::Tensor& source);

// source (B, C, hs, ws), x and y (B, h, w) source pixel positions (column, row) -> (B, C, h, w)
// in the source's dtype. Differentiable in x and y. A non-finite position samples 0.
// Throws InvalidArgument on bad shapes or an unsupported source.
at::Tensor SampleAtPixelsCpu(const at::Tensor& source, const at::Tensor& x, const at::Tensor& y);

}  // namespace m3vs::loss
