// The released code's normal-depth refinement, reproduced as it runs (bugs included) so that a
// run can match the release; the paper's version is normal_depth.cc.
#include <ATen/ATen.h>

#include <tuple>
#include <vector>

#include "m3vs/model/normal_depth.h"
#include "m3vs/util/errors.h"
#include "m3vs/util/tensor_checks.h"

namespace m3vs::model {
namespace {

// p (B, 3, H, W) -> the (H - 2) x (W - 2) window shifted by (dy, dx) in {0, 1, 2}.
at::Tensor Window(const at::Tensor& p, int64_t dy, int64_t dx) {
  const int64_t h = p.size(-2), w = p.size(-1);
  return p.narrow(-2, dy, h - 2).narrow(-1, dx, w - 2);
}

// F.normalize(v, dim = 1): v / max(|v|, 1e-12).
at::Tensor Normalize(const at::Tensor& v) {
  return v / v.norm(2, 1, /*keepdim=*/true).clamp_min(1e-12);
}

}  // namespace

std::string ToString(NormalDepthVariant v) {
  return v == NormalDepthVariant::kPaper ? "paper" : "release";
}

NormalDepthVariant ParseNormalDepthVariant(const std::string& name) {
  if (name == "paper") return NormalDepthVariant::kPaper;
  if (name == "release") return NormalDepthVariant::kRelease;
  throw InvalidArgument("normal_depth_variant: expected paper or release, got '" + name + "'");
}

at::Tensor DepthToNormalsRelease(const at::Tensor& depth, const at::Tensor& intrinsics) {
  CheckShape(depth, {kAnyDim, kAnyDim, kAnyDim}, "depth");
  CheckShape(intrinsics, {depth.size(0), 3, 3}, "intrinsics");
  const int64_t b = depth.size(0), h = depth.size(1), w = depth.size(2);
  CheckArg(h >= 3 && w >= 3, "DepthToNormalsRelease: depth must be at least 3 x 3");
  const auto opts = depth.options();
  const auto ys = at::arange(h, opts).view({h, 1}).expand({h, w});
  const auto xs = at::arange(w, opts).view({1, w}).expand({h, w});
  const auto pix = at::stack({xs, ys, at::ones({h, w}, opts)}).view({1, 3, h * w});
  const auto p = at::matmul(at::inverse(intrinsics.to(depth.dtype())), pix.expand({b, 3, h * w}))
                     .mul(depth.view({b, 1, h * w}))
                     .view({b, 3, h, w});
  const auto c = Window(p, 1, 1);
  const auto dx0 = c - Window(p, 1, 0), dx1 = c - Window(p, 1, 2);
  const auto dy0 = Window(p, 0, 1) - c, dy1 = Window(p, 2, 1) - c;
  const auto dx0y0 = Window(p, 0, 0) - c, dx0y1 = c - Window(p, 2, 0);
  const auto dx1y0 = Window(p, 0, 2) - c, dx1y1 = c - Window(p, 2, 2);
  const auto n =
      Normalize(Normalize(at::cross(dx1, dy1, 1)) + Normalize(at::cross(dx0, dy0, 1)) +
                Normalize(at::cross(dx0y1, dx0y0, 1)) + Normalize(at::cross(dx1y0, dx1y1, 1)));
  return at::constant_pad_nd(n, {1, 1, 1, 1}, 0.0);
}

at::Tensor NormalsToDepthRelease(const at::Tensor& depth,
                                 const at::Tensor& normals,
                                 const at::Tensor& intrinsics) {
  CheckShape(depth, {kAnyDim, kAnyDim, kAnyDim}, "depth");
  const int64_t b = depth.size(0), h = depth.size(1), w = depth.size(2);
  CheckShape(normals, {b, 3, h, w}, "normals");
  CheckShape(intrinsics, {b, 3, 3}, "intrinsics");
  CheckArg(h >= 3 && w >= 3, "NormalsToDepthRelease: depth must be at least 3 x 3");
  const auto k = intrinsics.to(depth.dtype());
  const auto fx = k.select(1, 0).select(1, 0).view({b, 1, 1});
  const auto fy = k.select(1, 1).select(1, 1).view({b, 1, 1});
  const auto cx = k.select(1, 0).select(1, 2).view({b, 1, 1});
  const auto cy = k.select(1, 1).select(1, 2).view({b, 1, 1});
  const auto opts = depth.options();
  const auto y = at::arange(1, h - 1, opts).view({1, h - 2, 1});
  const auto x = at::arange(1, w - 1, opts).view({1, 1, w - 2});
  const auto n = normals.narrow(2, 1, h - 2).narrow(3, 1, w - 2);
  const auto nx = n.select(1, 0), ny = n.select(1, 1), nz = n.select(1, 2);
  const auto d = depth.narrow(1, 1, h - 2).narrow(2, 1, w - 2);
  const auto ray_dot = [&](double ox, double oy) {
    return (x + ox - cx) / fx * nx + (y + oy - cy) / fy * ny + nz;
  };
  const auto dot = [&](double ox, double oy) {  // a denominator: exact zeros get +1e-3
    const auto v = ray_dot(ox, oy);
    return v + 1e-3 * (v == 0).to(v.dtype());
  };
  const auto numerator = ray_dot(0, 0);
  const auto y0 = dot(0, -1);
  // (prediction, row offset, column offset) in the release's write order; x1 and y1 use y0.
  const std::vector<std::tuple<at::Tensor, int64_t, int64_t>> writes = {{dot(-1, 0), 0, -1},
                                                                        {y0, -1, 0},
                                                                        {y0, 0, 1},
                                                                        {y0, 1, 0},
                                                                        {dot(-1, -1), -1, -1},
                                                                        {dot(1, -1), -1, 1},
                                                                        {dot(-1, 1), 1, -1},
                                                                        {dot(1, 1), 1, 1}};
  at::Tensor out = depth.clone();
  for (const auto& [denominator, dr, dc] : writes) {
    // The centres (1..h-2, 1..w-2) write at (centre + offset).
    out.narrow(1, 1 + dr, h - 2).narrow(2, 1 + dc, w - 2).copy_(numerator / denominator * d);
  }
  return out;
}

}  // namespace m3vs::model
