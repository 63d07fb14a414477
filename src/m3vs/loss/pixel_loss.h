// The pixel-wise terms of the M3VSNet loss (paper sec. 3.3.1) on the 1/4 grid: photometric with
// image-gradient consistency, SSIM, and edge-aware first/second-order depth smoothness.
// "Mean over valid elements" = sum(value * mask) / (number of valid pixels * channels); it is 0
// (not NaN) when nothing is valid.
#pragma once

#include <ATen/core/Tensor.h>

#include "m3vs/loss/loss_options.h"

namespace m3vs::loss {

// Elementwise penalty of a difference (kL1: |d|; kSmoothL1: Huber with beta 1).
at::Tensor ApplyPenalty(const at::Tensor& diff, Penalty penalty);

// Masks are (B, 1, h, w) per pixel (ValidMask::kGeometric) or (B, C, h, w) per element
// (ValidMask::kRelease), float {0, 1}.
// sum(values * mask) / max(1, number of valid elements). values (B, C, h, w) -> () scalar.
at::Tensor MaskedMean(const at::Tensor& values, const at::Tensor& mask);

struct PhotoTerms {
  at::Tensor colour;    // () mean over valid elements of penalty(I_ref - I'_src)
  at::Tensor gradient;  // () mean|d_x I_ref - d_x I'_src| + mean|d_y I_ref - d_y I'_src| over
                        // pixel pairs whose both pixels are valid (kGeometric), or whose first
                        // (lower-index) element is valid (kRelease, the release's m[..., :-1])
};

// ref, warped (B, C, h, w) float; valid (B, 1 or C, h, w) float {0, 1}.
PhotoTerms PhotometricLoss(const at::Tensor& ref,
                           const at::Tensor& warped,
                           const at::Tensor& valid,
                           Penalty penalty,
                           ValidMask pairs = ValidMask::kGeometric);

// The normalised 2-D window: (k, k) float32 summing to 1 (k = 11 or 3).
at::Tensor SsimWindowKernel(SsimWindow window, const at::TensorOptions& options);

// Windowed SSIM whose local statistics are weighted by the mask (normalised convolution: mu =
// conv(M x) / conv(M), sigma^2 = conv(M x^2) / conv(M) - mu^2, ...). Outside the image the window
// is truncated the same way. x, y (B, C, h, w); mask (B, 1, h, w) float {0, 1} -> S (B, C, h, w);
// S is only meaningful where mask = 1.
at::Tensor MaskedSsimMap(const at::Tensor& x,
                         const at::Tensor& y,
                         const at::Tensor& mask,
                         SsimWindow window,
                         double c1,
                         double c2);

// kWindowed: mean over valid elements of (1 - S) / 2 (paper). kReleaseStrip: 1 - mean(S) of the
// release's flattened 1 x N strip of valid values. ref, warped (B, C, h, w); valid (B, 1, h, w).
at::Tensor SsimLoss(const at::Tensor& ref,
                    const at::Tensor& warped,
                    const at::Tensor& valid,
                    const SsimOptions& options);

struct SmoothTerms {
  at::Tensor first;   // () mean(e^{-a2 |d_x I|} |d_x Z|) + mean(e^{-a2 |d_y I|} |d_y Z|)
  at::Tensor second;  // () the same with second differences and a3
};

// Edge-aware smoothness over all pixels (no mask). |dI| is the channel mean of |dI|.
// depth (B, h, w); image (B, C, h, w) in [0, 1] (the reference colours at the 1/4 grid).
SmoothTerms SmoothnessLoss(const at::Tensor& depth,
                           const at::Tensor& image,
                           double alpha_first,
                           double alpha_second);

}  // namespace m3vs::loss
