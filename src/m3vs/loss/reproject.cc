#include "m3vs/loss/reproject.h"

#include <ATen/ATen.h>

#include "m3vs/geometry/camera.h"
#include "m3vs/loss/pixel_sampler.h"
#include "m3vs/util/errors.h"
#include "m3vs/util/tensor_checks.h"

namespace m3vs::loss {
namespace {

// Bilinear, matching torch.nn.functional.grid_sample's enums.
constexpr int64_t kBilinear = 0;
constexpr int64_t kZerosPadding = 0;
constexpr int64_t kBorderPadding = 1;

// Sampling tolerance: a reference pixel whose projection lands within this many pixels outside
// the source border still counts as inside (round-off of an exact identity warp) and is clamped.
constexpr double kBorderTolerance = 1e-3;

// (B, h, w, 2) normalised grid for grid_sampler(align_corners=true) from pixel positions.
at::Tensor NormalisedGrid(const at::Tensor& x, const at::Tensor& y, int64_t height, int64_t width) {
  CheckArg(height >= 2 && width >= 2, "loss: maps must be at least 2 x 2 pixels to be sampled");
  return at::stack({x * (2.0 / (width - 1)) - 1.0, y * (2.0 / (height - 1)) - 1.0}, -1);
}

}  // namespace

at::Tensor ScaleIntrinsics(const at::Tensor& intrinsics, double scale) {
  auto s = at::ones({3, 1}, intrinsics.options());
  s.narrow(0, 0, 2).fill_(scale);
  return intrinsics * s;  // rows 0 and 1 scaled
}

at::Tensor SourceFromReference(const at::Tensor& ref_extrinsics, const at::Tensor& src_extrinsics) {
  const auto e_ref = ref_extrinsics.to(at::kDouble);
  const auto e_src = src_extrinsics.to(at::kDouble);
  return at::matmul(e_src, geometry::Inverse4x4(e_ref)).to(ref_extrinsics.scalar_type());
}

Reprojection ProjectToSource(const at::Tensor& depth,
                             const at::Tensor& ref_intrinsics,
                             const at::Tensor& src_intrinsics,
                             const at::Tensor& src_from_ref,
                             int64_t src_height,
                             int64_t src_width,
                             double min_depth) {
  CheckShape(depth, {kAnyDim, kAnyDim, kAnyDim}, "depth");
  const int64_t b = depth.size(0);
  const int64_t h = depth.size(1);
  const int64_t w = depth.size(2);
  CheckShape(ref_intrinsics, {b, 3, 3}, "ref_intrinsics");
  CheckShape(src_intrinsics, {b, 3, 3}, "src_intrinsics");
  CheckShape(src_from_ref, {b, 4, 4}, "src_from_ref");

  // p_src ~ M (u, v, 1) d + m with M = K_src R K_ref^-1 and m = K_src t (in double, then cast).
  const auto k_ref = ref_intrinsics.to(at::kDouble);
  const auto k_src = src_intrinsics.to(at::kDouble);
  const auto t = src_from_ref.to(at::kDouble);
  const auto rot = t.narrow(1, 0, 3).narrow(2, 0, 3);
  const auto trans = t.narrow(1, 0, 3).narrow(2, 3, 1);
  const auto m_rot =
      at::matmul(at::matmul(k_src, rot), geometry::Inverse3x3(k_ref)).to(depth.dtype());
  const auto m_trans = at::matmul(k_src, trans).to(depth.dtype());  // (B, 3, 1)

  const auto opts = depth.options().requires_grad(false);
  const auto xs = at::arange(w, opts).view({1, w}).expand({h, w});
  const auto ys = at::arange(h, opts).view({h, 1}).expand({h, w});
  const auto pix = at::stack({xs, ys, at::ones({h, w}, opts)}, 0).view({3, h * w});

  const auto d = depth.reshape({b, 1, h * w});
  const auto p = at::matmul(m_rot, pix) * d + m_trans;  // (B, 3, h*w)
  const auto z = p.select(1, 2);                        // camera z (K's last row is 0 0 1)
  const auto front = z > min_depth;
  const auto z_safe = at::where(front, z, at::ones_like(z));
  auto x = (p.select(1, 0) / z_safe).clamp(-2.0, src_width + 1.0);
  auto y = (p.select(1, 1) / z_safe).clamp(-2.0, src_height + 1.0);

  const auto inside = (x >= -kBorderTolerance) & (x <= src_width - 1 + kBorderTolerance) &
                      (y >= -kBorderTolerance) & (y <= src_height - 1 + kBorderTolerance);
  const auto valid = front & inside & (d.squeeze(1) > min_depth);
  x = at::where(valid, x.clamp(0.0, src_width - 1.0), x);
  y = at::where(valid, y.clamp(0.0, src_height - 1.0), y);
  return {x.view({b, h, w}), y.view({b, h, w}), valid.view({b, h, w})};
}

at::Tensor SampleAtPixels(const at::Tensor& source, const at::Tensor& x, const at::Tensor& y) {
  CheckShape(source, {kAnyDim, kAnyDim, kAnyDim, kAnyDim}, "source");
  if (PixelSamplerSupports(source)) return SampleAtPixelsCpu(source, x, y);
  const auto grid =
      NormalisedGrid(x.to(source.dtype()), y.to(source.dtype()), source.size(2), source.size(3));
  return at::grid_sampler(source, grid, kBilinear, kZerosPadding, /*align_corners=*/true);
}

at::Tensor ResampleAligned(const at::Tensor& map, int64_t out_h, int64_t out_w, double step) {
  CheckShape(map, {kAnyDim, kAnyDim, kAnyDim, kAnyDim}, "map");
  const auto opts = map.options().requires_grad(false);
  const auto xs = (at::arange(out_w, opts) * step).view({1, out_w}).expand({out_h, out_w});
  const auto ys = (at::arange(out_h, opts) * step).view({out_h, 1}).expand({out_h, out_w});
  const auto grid = NormalisedGrid(xs, ys, map.size(2), map.size(3))
                        .unsqueeze(0)
                        .expand({map.size(0), out_h, out_w, 2});
  return at::grid_sampler(map, grid, kBilinear, kBorderPadding, /*align_corners=*/true);
}

}  // namespace m3vs::loss
