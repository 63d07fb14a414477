// The SIMD row kernels behind FusedVarianceCostVolume (fused_cost_volume.h), forward and
// backward, without input checks or autograd: internal to the model module (the public entry
// points and the autograd function are in fused_cost_volume.cc). See docs/model.md for the design.
#pragma once

#include <ATen/core/Tensor.h>

#include "m3vs/geometry/projection.h"

namespace m3vs::model::fused_kernel {

// features (B, V, C, Hf, Wf) -> channels-last (B, V, Hf, Wf, C) flat in `dtype`, followed by one
// zero row of C values (the "sink" that taps outside the source read).
at::Tensor ChannelsLast(const at::Tensor& features, at::ScalarType dtype);

// The variance volume (B, C, D, h, w) of the window `win` (resolved, inside the feature grid).
//   features  (B, V, C, Hf, Wf) contiguous, CPU float32 / float64 / bfloat16
//   feat      ChannelsLast(features) in the features' dtype, or undefined (made here)
//   hom       (B, V, 12) double, contiguous: per view [K_s R K_r^-1 | K_s t] row-major
//   depths    (B, D) double, contiguous
//   out       (B, C, D, h, w) in the features' dtype with contiguous rows (checked by the
//             caller), or undefined (allocated contiguous here); returned
at::Tensor Forward(const at::Tensor& features,
                   at::Tensor feat,
                   const at::Tensor& hom,
                   const at::Tensor& depths,
                   const geometry::PixelWindow& win,
                   at::Tensor out = {});

// d loss / d features (B, V, C, Hf, Wf) in the features' dtype (float32 or float64; bfloat16 is
// computed in float32) for the upstream gradient grad_out (B, C, D, h, w); the other arguments as
// in Forward. Deterministic: one gradient buffer per row range, summed in a fixed order.
at::Tensor Backward(const at::Tensor& features,
                    const at::Tensor& hom,
                    const at::Tensor& depths,
                    const geometry::PixelWindow& win,
                    const at::Tensor& grad_out);

}  // namespace m3vs::model::fused_kernel
