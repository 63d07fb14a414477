// Fused warp-and-variance cost volume for CPU: the MVSNet variance volume of VarianceCostVolume
// (cost_volume.h) without materialising any warped (B, C, D, h, w) volume.
#pragma once

#include <ATen/core/Tensor.h>
#include <c10/core/Device.h>

#include "m3vs/geometry/projection.h"

namespace m3vs::model {

// variance = sum_v(w_v^2)/V - (sum_v(w_v)/V)^2 over the V views, w_0 being the reference feature
// repeated over depth and w_v (v >= 1) the source feature bilinearly sampled (zero padding,
// align_corners = true, as grid_sample) where the reference pixel at depth d projects.
//   features     (B, V, C, Hf, Wf) float32, float64 or bfloat16 on the CPU; view 0 = reference
//   intrinsics   (B, V, 3, 3) at the FEATURE resolution
//   extrinsics   (B, V, 4, 4) cam_from_world
//   depth_values (B, D)
//   window       the reference pixels to build (default: the whole feature grid)
// Returns (B, C, D, h, w) in the features' dtype, (h, w) = the window's size.
// Geometry (homographies, source pixel coordinates, bilinear weights) is computed in double;
// accumulation is in float (double for float64 features). Samples in front of no camera
// (z <= geometry::kMinDepth) are 0.
// Differentiable in `features` only (hand-written backward, recomputes the samples; cameras and
// depths get no gradient, as in HomographyWarp). Backward holds one (B, V, Hf, Wf, C) gradient
// buffer per intra-op thread, reduced at the end (race-free and deterministic).
// Throws InvalidArgument on bad shapes, CUDA tensors or unsupported dtypes.
at::Tensor FusedVarianceCostVolume(const at::Tensor& features,
                                   const at::Tensor& intrinsics,
                                   const at::Tensor& extrinsics,
                                   const at::Tensor& depth_values,
                                   const geometry::PixelWindow& window = {});

// Features laid out for the fused kernel: channels-last (B, V, Hf, Wf, C) and one zero row, in
// the features' dtype. Depth-slab inference builds every slab of a view from the same features;
// preparing them once saves a copy of all the features per slab.
struct FusedFeatures {
  at::Tensor features;       // (B, V, C, Hf, Wf), contiguous
  at::Tensor channels_last;  // flat
};
FusedFeatures PrepareFusedFeatures(const at::Tensor& features);
// As above from prepared features; inference only (throws InvalidArgument if the features
// require grad with autograd on).
at::Tensor FusedVarianceCostVolume(const FusedFeatures& prepared,
                                   const at::Tensor& intrinsics,
                                   const at::Tensor& extrinsics,
                                   const at::Tensor& depth_values,
                                   const geometry::PixelWindow& window = {});

// As above, written into `out` (B, C, D, h, w) of the features' dtype: a view whose rows of w
// values are contiguous (a depth slab of a larger buffer, say); nothing else of out's storage is
// touched. Inference only.
void FusedVarianceCostVolumeInto(const FusedFeatures& prepared,
                                 const at::Tensor& intrinsics,
                                 const at::Tensor& extrinsics,
                                 const at::Tensor& depth_values,
                                 const geometry::PixelWindow& window,
                                 const at::Tensor& out);

// True when FusedVarianceCostVolume accepts these features: CPU, float32 / float64 / bfloat16.
// Which kernel a volume is built with is chosen by CostVolumeBuilder (cost_volume.h).
bool FusedCostVolumeSupports(const at::Tensor& features);
bool FusedCostVolumeSupports(const c10::Device& device, at::ScalarType dtype);

}  // namespace m3vs::model
