// Variance cost volume (MVSNet), accumulated one view at a time, and CostVolumeBuilder: the one
// place that chooses between the fused CPU kernel and the ATen path.
#pragma once

#include <ATen/core/Tensor.h>
#include <c10/core/Device.h>

#include <cstdint>
#include <optional>

#include "m3vs/geometry/projection.h"
#include "m3vs/model/fused_cost_volume.h"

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
// Same as CostVolumeBuilder(options.kernel, features.device(), features.scalar_type()).Build(...).
at::Tensor VarianceCostVolume(const at::Tensor& features,
                              const at::Tensor& intrinsics,
                              const at::Tensor& extrinsics,
                              const at::Tensor& depth_values,
                              const CostVolumeOptions& options = {});

// The kernel is resolved once, from the requested one and the features' device and dtype; every
// volume is then built with it (the network builds several per forward: depth slabs, tiles).
class CostVolumeBuilder {
 public:
  // kAuto: kFused where the fused kernel takes the features (FusedSupports), else kAten. An
  // explicit kFused stays kFused; Build then throws InvalidArgument for features it cannot take.
  CostVolumeBuilder(CostVolumeKernel kernel, const c10::Device& device, at::ScalarType dtype);

  // True for CPU float32 / float64 / bfloat16: what FusedVarianceCostVolume accepts.
  static bool FusedSupports(const c10::Device& device, at::ScalarType dtype);

  CostVolumeKernel kernel() const { return kernel_; }  // kFused or kAten, never kAuto
  bool fused() const { return kernel_ == CostVolumeKernel::kFused; }

  // Inference (no autograd): lays `features` out once for the fused kernel, so that every later
  // Build from these same features (the same tensor) reuses the layout instead of copying all
  // the features per slab or tile (those builds must then run without autograd recording:
  // InvalidArgument otherwise). Does nothing for kAten.
  void Prepare(const at::Tensor& features);

  // The variance volume of VarianceCostVolume (shapes there) for `window`; depth_chunk as in
  // CostVolumeOptions (kAten without autograd only). `out`, if defined, is a (B, C, D, h, w)
  // tensor with contiguous rows (a slab of a larger buffer, say) in any floating dtype: it
  // receives the volume (converted) and is returned; from prepared features of out's dtype the
  // fused kernel writes there directly. Otherwise the volume is returned in the features' dtype.
  at::Tensor Build(const at::Tensor& features,
                   const at::Tensor& intrinsics,
                   const at::Tensor& extrinsics,
                   const at::Tensor& depth_values,
                   const geometry::PixelWindow& window = {},
                   int64_t depth_chunk = 0,
                   const at::Tensor& out = {}) const;

 private:
  CostVolumeKernel kernel_;
  at::Tensor prepared_source_;             // the features given to Prepare
  std::optional<FusedFeatures> prepared_;  // their fused layout
};

}  // namespace m3vs::model
