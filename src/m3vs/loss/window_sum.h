// The SSIM terms' window sums: each (H, W) plane correlated with the separable window f f^T,
// zero outside the plane. A single-channel conv2d with a 1 x k kernel, which is what the loss
// used, runs at about 0.5 GFLOP/s on the CPU in its backward; these are two 1-D passes over
// contiguous rows, forward and backward.
#pragma once

#include <ATen/core/Tensor.h>

namespace m3vs::loss {

// t (..., H, W) float32 or float64 on the CPU, factor (k,) odd k (no gradient) -> (..., H, W):
// out[y, x] = sum_{i, j} f[i] f[j] t[y + i - k / 2, x + j - k / 2] (zero outside). Differentiable
// in t (the adjoint: the same sums with f reversed). Other devices or dtypes: conv2d.
at::Tensor WindowSum(const at::Tensor& t, const at::Tensor& factor);

}  // namespace m3vs::loss
