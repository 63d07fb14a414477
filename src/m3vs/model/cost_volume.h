// Variance cost volume (MVSNet), accumulated one view at a time.
#pragma once

#include <ATen/core/Tensor.h>

#include <cstdint>

#include "m3vs/geometry/projection.h"

namespace m3vs::model {

// Which implementation builds the volume (both compute the same variance; tests compare them).
enum class CostVolumeKernel {
  kAuto,   // kFused for CPU float32 / float64 / bfloat16 features, kAten otherwise (CUDA, half)
  kFused,  // FusedVarianceCostVolume (fused_cost_volume.h): CPU only, no warped volume at all
  kAten,   // HomographyWarp + grid_sampler per source view: the reference implementation
};

struct CostVolumeOptions {
  CostVolumeKernel kernel = CostVolumeKernel::kAuto;
  // kAten only: depth planes warped per step when no gradient is recorded (inference); 0 = all D
  // at once. Bounds the extra memory of the warp to one (B, C, chunk, h, w) block. The fused
  // kernel never holds a warped block, so it ignores this.
  int64_t depth_chunk = 0;
  // The reference pixels to build (default: the whole feature grid).
  geometry::PixelWindow window;
};

// variance = sum_v(w_v^2)/V - (sum_v(w_v)/V)^2 over the V views (reference included, its warp is
// its own feature repeated over depth).
//   features     (B, V, C, Hf, Wf) float, view 0 is the reference
//   intrinsics   (B, V, 3, 3) at the FEATURE resolution
//   extrinsics   (B, V, 4, 4) cam_from_world
//   depth_values (B, D)
// Returns (B, C, D, h, w) in the features' dtype, (h, w) = the window's size.
// kFused: see FusedVarianceCostVolume; its only large allocation is the output.
// kAten: with autograd recording, the sums are out of place (differentiable). Without (NoGrad or
// InferenceMode) they are accumulated in place: two (B, C, D, h, w) accumulators plus one
// depth chunk of one warped view are alive at a time; the result reuses an accumulator.
at::Tensor VarianceCostVolume(const at::Tensor& features,
                              const at::Tensor& intrinsics,
                              const at::Tensor& extrinsics,
                              const at::Tensor& depth_values,
                              const CostVolumeOptions& options = {});

}  // namespace m3vs::model
