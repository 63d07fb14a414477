#include "m3vs/model/cost_volume.h"

#include <ATen/ATen.h>
#include <c10/core/GradMode.h>

#include <algorithm>
#include <string>

#include "m3vs/geometry/homography_warp.h"
#include "m3vs/model/fused_cost_volume.h"
#include "m3vs/util/errors.h"
#include "m3vs/util/tensor_checks.h"

namespace m3vs::model {
namespace {

// The reference implementation: HomographyWarp of every source view, summed (inputs checked).
at::Tensor AtenVarianceCostVolume(const at::Tensor& features,
                                  const at::Tensor& intrinsics,
                                  const at::Tensor& extrinsics,
                                  const at::Tensor& depth_values,
                                  const geometry::PixelWindow& window,
                                  int64_t depth_chunk) {
  const int64_t b = features.size(0), v = features.size(1), c = features.size(2);
  const int64_t d = depth_values.size(1);
  const auto win = window.Resolve(features.size(3), features.size(4));
  const int64_t h = win.height, w = win.width;

  auto ref = features.select(1, 0).narrow(2, win.y0, h).narrow(3, win.x0, w);  // (B, C, h, w)
  auto ref_volume = ref.unsqueeze(2).expand({b, c, d, h, w});
  auto ref_k = intrinsics.select(1, 0), ref_e = extrinsics.select(1, 0);
  const double inv_v = 1.0 / static_cast<double>(v);

  if (c10::GradMode::is_enabled()) {
    auto sum = ref_volume, sq_sum = ref_volume.pow(2);
    for (int64_t i = 1; i < v; ++i) {
      auto warped = geometry::HomographyWarp(features.select(1, i),
                                             intrinsics.select(1, i),
                                             extrinsics.select(1, i),
                                             ref_k,
                                             ref_e,
                                             depth_values,
                                             win);
      sum = sum + warped;
      sq_sum = sq_sum + warped.pow(2);
    }
    return sq_sum * inv_v - (sum * inv_v).pow(2);
  }

  auto sum = ref_volume.contiguous();
  auto sq_sum = sum.pow(2);
  const int64_t chunk = depth_chunk > 0 ? std::min(depth_chunk, d) : d;
  for (int64_t i = 1; i < v; ++i) {
    for (int64_t d0 = 0; d0 < d; d0 += chunk) {
      const int64_t n = std::min(chunk, d - d0);
      auto warped = geometry::HomographyWarp(features.select(1, i),
                                             intrinsics.select(1, i),
                                             extrinsics.select(1, i),
                                             ref_k,
                                             ref_e,
                                             depth_values.narrow(1, d0, n),
                                             win);
      sum.narrow(2, d0, n).add_(warped);
      sq_sum.narrow(2, d0, n).add_(warped.pow_(2));
    }
  }
  sum.mul_(inv_v).pow_(2);
  return sq_sum.mul_(inv_v).sub_(sum);
}

void CheckInputs(const at::Tensor& features,
                 const at::Tensor& intrinsics,
                 const at::Tensor& extrinsics,
                 const at::Tensor& depth_values,
                 int64_t depth_chunk) {
  CheckShape(features, {kAnyDim, kAnyDim, kAnyDim, kAnyDim, kAnyDim}, "features");
  CheckFloating(features, "features");
  const int64_t b = features.size(0), v = features.size(1);
  CheckArg(v >= 2, "VarianceCostVolume: need at least 2 views, got " + std::to_string(v));
  CheckShape(intrinsics, {b, v, 3, 3}, "intrinsics");
  CheckShape(extrinsics, {b, v, 4, 4}, "extrinsics");
  CheckShape(depth_values, {b, kAnyDim}, "depth_values");
  CheckArg(depth_chunk >= 0, "CostVolumeOptions.depth_chunk must be >= 0");
}

}  // namespace

CostVolumeBuilder::CostVolumeBuilder(CostVolumeKernel kernel,
                                     const c10::Device& device,
                                     at::ScalarType dtype)
    : kernel_(kernel) {
  if (kernel_ == CostVolumeKernel::kAuto) {
    kernel_ = FusedSupports(device, dtype) ? CostVolumeKernel::kFused : CostVolumeKernel::kAten;
  }
}

bool CostVolumeBuilder::FusedSupports(const c10::Device& device, at::ScalarType dtype) {
  return FusedCostVolumeSupports(device, dtype);
}

void CostVolumeBuilder::Prepare(const at::Tensor& features) {
  if (!fused()) return;
  prepared_ = PrepareFusedFeatures(features);
  prepared_source_ = features;
}

at::Tensor CostVolumeBuilder::Build(const at::Tensor& features,
                                    const at::Tensor& intrinsics,
                                    const at::Tensor& extrinsics,
                                    const at::Tensor& depth_values,
                                    const geometry::PixelWindow& window,
                                    int64_t depth_chunk,
                                    const at::Tensor& out) const {
  CheckInputs(features, intrinsics, extrinsics, depth_values, depth_chunk);
  at::Tensor volume;
  if (!fused()) {
    volume =
        AtenVarianceCostVolume(features, intrinsics, extrinsics, depth_values, window, depth_chunk);
  } else if (prepared_ && prepared_source_.is_same(features)) {
    if (out.defined() && out.scalar_type() == features.scalar_type()) {  // straight into out
      FusedVarianceCostVolumeInto(*prepared_, intrinsics, extrinsics, depth_values, window, out);
      return out;
    }
    volume = FusedVarianceCostVolume(*prepared_, intrinsics, extrinsics, depth_values, window);
  } else {
    volume = FusedVarianceCostVolume(features, intrinsics, extrinsics, depth_values, window);
  }
  if (!out.defined()) return volume;
  out.copy_(volume);
  return out;
}

at::Tensor VarianceCostVolume(const at::Tensor& features,
                              const at::Tensor& intrinsics,
                              const at::Tensor& extrinsics,
                              const at::Tensor& depth_values,
                              const CostVolumeOptions& options) {
  CheckInputs(features, intrinsics, extrinsics, depth_values, options.depth_chunk);
  return CostVolumeBuilder(options.kernel, features.device(), features.scalar_type())
      .Build(features, intrinsics, extrinsics, depth_values, options.window, options.depth_chunk);
}

}  // namespace m3vs::model
