// Bilinear sampling of a source map at pixel positions, for the loss's warps: the same values as
// grid_sample (bilinear, zeros outside, align_corners = true) at the positions x, y themselves,
// and its gradient in x and y. The source is read channels-last, so each tap is one run of C
// values; ATen's CPU grid_sampler reads the C planes one by one (10 ms for 2x128x64x80 here).
#pragma once

#include <ATen/core/Tensor.h>

#include "m3vs/loss/loss_options.h"

namespace m3vs::loss {

// True when SampleAtPixelsCpu takes `source`: a float32 or float64 CPU tensor that needs no
// gradient (the loss's images and VGG16 features are constants; only the positions, through the
// depth, are differentiated).
bool PixelSamplerSupports(const at::Tensor& source);

// source (B, C, hs, ws), x and y (B, h, w) source pixel positions (column, row) -> (B, C, h, w)
// in the source's dtype. Differentiable in x and y. A non-finite position samples 0.
// Throws InvalidArgument on bad shapes or an unsupported source.
at::Tensor SampleAtPixelsCpu(const at::Tensor& source, const at::Tensor& x, const at::Tensor& y);

// One source view's feature term, fused: the numerator and denominator of
//   MaskedMean(ApplyPenalty(ref - SampleAtPixelsCpu(source, x, y), penalty), mask)
// without the (B, C, h, w) sample, difference, penalty and mask (and their gradients), which
// cost 5-8 passes over 42 MB per VGG layer 8 map and source view. The samples are the same bit
// for bit; only the order of the sum differs.
struct SampledPenaltySum {
  at::Tensor sum;    // () sum of mask * penalty over (b, c, h, w), differentiable in x and y
  at::Tensor count;  // () the elements counted: C per valid pixel, or each element > 0 (release)
};

// ref (B, h, w, C) and source (B, hs, ws, C) channels-last, both float32 or float64, CPU, needing
// no gradient; x, y (B, h, w) source pixel positions in that dtype; valid (B, h, w) bool per
// pixel (ValidMask::kGeometric), or undefined for the release's rule (each element whose sample
// is > 0). Throws InvalidArgument on bad shapes or an unsupported input.
SampledPenaltySum SampledPenaltySumCpu(const at::Tensor& ref,
                                       const at::Tensor& source,
                                       const at::Tensor& x,
                                       const at::Tensor& y,
                                       const at::Tensor& valid,
                                       Penalty penalty);

}  // namespace m3vs::loss
