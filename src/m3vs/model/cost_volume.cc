#include "m3vs/model/cost_volume.h"

#include <ATen/ATen.h>
#include <c10/core/GradMode.h>

#include <algorithm>

#include "m3vs/geometry/homography_warp.h"
#include "m3vs/model/fused_cost_volume.h"
#include "m3vs/util/errors.h"
#include "m3vs/util/tensor_checks.h"

namespace m3vs::model {

at::Tensor VarianceCostVolume(const at::Tensor& features,
                              const at::Tensor& intrinsics,
                              const at::Tensor& extrinsics,
                              const at::Tensor& depth_values,
                              const CostVolumeOptions& options) {
  CheckShape(features, {kAnyDim, kAnyDim, kAnyDim, kAnyDim, kAnyDim}, "features");
  CheckFloating(features, "features");
  const int64_t b = features.size(0), v = features.size(1), c = features.size(2);
  CheckArg(v >= 2, "VarianceCostVolume: need at least 2 views, got " + std::to_string(v));
  CheckShape(intrinsics, {b, v, 3, 3}, "intrinsics");
  CheckShape(extrinsics, {b, v, 4, 4}, "extrinsics");
  CheckShape(depth_values, {b, kAnyDim}, "depth_values");
  CheckArg(options.depth_chunk >= 0, "CostVolumeOptions.depth_chunk must be >= 0");
  const bool fused =
      options.kernel == CostVolumeKernel::kFused ||
      (options.kernel == CostVolumeKernel::kAuto && FusedCostVolumeSupports(features));
  if (fused) {
    return FusedVarianceCostVolume(features, intrinsics, extrinsics, depth_values, options.window);
  }
  const int64_t d = depth_values.size(1);
  const auto win = options.window.Resolve(features.size(3), features.size(4));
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
  const int64_t chunk = options.depth_chunk > 0 ? std::min(options.depth_chunk, d) : d;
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

}  // namespace m3vs::model
