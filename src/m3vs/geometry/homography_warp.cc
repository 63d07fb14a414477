#include "m3vs/geometry/homography_warp.h"

#include <ATen/ATen.h>
#include <torch/csrc/autograd/grad_mode.h>

#include "m3vs/geometry/camera.h"
#include "m3vs/util/errors.h"
#include "m3vs/util/tensor_checks.h"

namespace m3vs::geometry {
namespace {

// Out-of-range normalised coordinate: grid_sample with zero padding returns 0 there.
constexpr double kOutside = -2.0;
constexpr double kEdgeTolerance = 1e-3;

void CheckCameras(
    int64_t b, const at::Tensor& k, const at::Tensor& e, const char* k_name, const char* e_name) {
  CheckShape(k, {b, 3, 3}, k_name);
  CheckShape(e, {b, 4, 4}, e_name);
}

}  // namespace

at::Tensor NormalizePixels(const at::Tensor& pixels, int64_t height, int64_t width) {
  CheckArg(height > 1 && width > 1, "NormalizePixels: the map must be at least 2x2");
  auto x = pixels.select(-1, 0) / ((width - 1) / 2.0) - 1.0;
  auto y = pixels.select(-1, 1) / ((height - 1) / 2.0) - 1.0;
  return at::stack({x, y}, -1);
}

at::Tensor SampleBilinear(const at::Tensor& src, const at::Tensor& grid, Padding padding) {
  CheckShape(src, {kAnyDim, kAnyDim, kAnyDim, kAnyDim}, "src");
  CheckShape(grid, {src.size(0), kAnyDim, kAnyDim, 2}, "grid");
  // interpolation_mode 0 = bilinear, padding_mode 0 = zeros, 1 = border (grid_sample's enums).
  return at::grid_sampler(src,
                          grid.to(src.dtype()),
                          /*interpolation_mode=*/0,
                          /*padding_mode=*/padding == Padding::kZeros ? 0 : 1,
                          /*align_corners=*/true);
}

at::Tensor HomographyWarp(const at::Tensor& src_feature,
                          const at::Tensor& src_intrinsics,
                          const at::Tensor& src_cam_from_world,
                          const at::Tensor& ref_intrinsics,
                          const at::Tensor& ref_cam_from_world,
                          const at::Tensor& depth_values,
                          const PixelWindow& ref_window) {
  CheckShape(src_feature, {kAnyDim, kAnyDim, kAnyDim, kAnyDim}, "src_feature");
  CheckFloating(src_feature, "src_feature");
  const int64_t b = src_feature.size(0), c = src_feature.size(1);
  const int64_t hs = src_feature.size(2), ws = src_feature.size(3);
  CheckCameras(b, src_intrinsics, src_cam_from_world, "src_intrinsics", "src_cam_from_world");
  CheckCameras(b, ref_intrinsics, ref_cam_from_world, "ref_intrinsics", "ref_cam_from_world");
  CheckShape(depth_values, {b, kAnyDim}, "depth_values");
  CheckSameDevice(src_feature, depth_values, "depth_values");
  const int64_t d = depth_values.size(1);
  const PixelWindow win = ref_window.Resolve(hs, ws);
  const int64_t h = win.height, w = win.width;

  at::Tensor grid;  // (B, D*h, w, 2)
  {
    torch::NoGradGuard no_grad;
    // Geometry in float32 at least (bf16 pixel coordinates would be off by pixels).
    const auto dtype = src_feature.scalar_type() == at::kDouble ? at::kDouble : at::kFloat;
    const auto opts = src_feature.options().dtype(dtype);
    auto src_k = src_intrinsics.to(opts), ref_k = ref_intrinsics.to(opts);
    // src_from_ref, acting on camera points; then the pixel transform K_s R K_r^-1, K_s t.
    auto src_from_ref = RelativeTransform(src_cam_from_world.to(opts), ref_cam_from_world.to(opts));
    auto rot = at::matmul(src_k,
                          at::matmul(src_from_ref.narrow(1, 0, 3).narrow(2, 0, 3),
                                     Inverse3x3(ref_k)));                          // (B, 3, 3)
    auto trans = at::matmul(src_k, src_from_ref.narrow(1, 0, 3).narrow(2, 3, 1));  // (B, 3, 1)
    auto rays = at::matmul(rot, PixelGrid(win, opts));                             // (B, 3, hw)
    auto depths = depth_values.to(opts).view({b, 1, d, 1});
    auto p = rays.unsqueeze(2) * depths + trans.unsqueeze(2);  // (B, 3, D, hw)
    auto z = p.select(1, 2);                                   // (B, D, hw)
    auto front = z > kMinDepth;
    auto xy = p.narrow(1, 0, 2) / at::clamp_min(z, kMinDepth).unsqueeze(1);  // (B, 2, D, hw)
    grid = NormalizePixels(xy.permute({0, 2, 3, 1}), hs, ws);                // (B, D, hw, 2)
    grid = at::where(front.unsqueeze(-1), grid, at::full({}, kOutside, opts));
    grid = grid.view({b, d * h, w, 2});
  }
  auto warped = SampleBilinear(src_feature, grid);  // (B, C, D*h, w)
  return warped.view({b, c, d, h, w});
}

DepthWarp WarpByDepth(const at::Tensor& depth,
                      const at::Tensor& ref_intrinsics,
                      const at::Tensor& src_intrinsics,
                      const at::Tensor& src_from_ref,
                      int64_t src_height,
                      int64_t src_width,
                      double min_depth) {
  CheckShape(depth, {kAnyDim, kAnyDim, kAnyDim}, "depth");
  CheckFloating(depth, "depth");
  const int64_t b = depth.size(0), h = depth.size(1), w = depth.size(2);
  CheckShape(ref_intrinsics, {b, 3, 3}, "ref_intrinsics");
  CheckShape(src_intrinsics, {b, 3, 3}, "src_intrinsics");
  CheckShape(src_from_ref, {b, 4, 4}, "src_from_ref");
  CheckArg(src_height > 1 && src_width > 1, "WarpByDepth: the source must be at least 2x2");

  // p_src ~ M (u, v, 1) d + m with M = K_src R K_ref^-1 and m = K_src t (in double, then cast).
  const auto k_ref = ref_intrinsics.to(at::kDouble);
  const auto k_src = src_intrinsics.to(at::kDouble);
  const auto t = src_from_ref.to(at::kDouble);
  const auto rot = t.narrow(1, 0, 3).narrow(2, 0, 3);
  const auto trans = t.narrow(1, 0, 3).narrow(2, 3, 1);
  const auto m_rot = at::matmul(at::matmul(k_src, rot), Inverse3x3(k_ref)).to(depth.dtype());
  const auto m_trans = at::matmul(k_src, trans).to(depth.dtype());  // (B, 3, 1)

  const auto d = depth.reshape({b, 1, h * w});
  const auto p = at::matmul(m_rot, PixelGrid({0, 0, w, h}, depth.options())) * d + m_trans;
  const auto z = p.select(1, 2);  // camera z (K's last row is 0 0 1)
  const auto front = z > min_depth;
  const auto z_safe = at::where(front, z, at::ones_like(z));
  auto x = (p.select(1, 0) / z_safe).clamp(-2.0, src_width + 1.0);
  auto y = (p.select(1, 1) / z_safe).clamp(-2.0, src_height + 1.0);
  // A projection up to kEdgeTolerance pixels outside the border (round-off of an exact identity
  // warp) still counts as inside, and is clamped onto it.
  const auto inside = (x >= -kEdgeTolerance) & (x <= src_width - 1 + kEdgeTolerance) &
                      (y >= -kEdgeTolerance) & (y <= src_height - 1 + kEdgeTolerance);
  const auto valid = front & inside & (d.squeeze(1) > min_depth);
  x = at::where(valid, x.clamp(0.0, src_width - 1.0), x);
  y = at::where(valid, y.clamp(0.0, src_height - 1.0), y);

  DepthWarp out;
  out.pixels = at::stack({x.view({b, h, w}), y.view({b, h, w})}, -1);
  out.grid = NormalizePixels(out.pixels, src_height, src_width);
  out.valid = valid.view({b, h, w});
  return out;
}

}  // namespace m3vs::geometry
