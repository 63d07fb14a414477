#include "m3vs/model/normal_depth.h"

#include <ATen/ATen.h>

#include <array>
#include <utility>

#include "m3vs/geometry/projection.h"
#include "m3vs/util/errors.h"
#include "m3vs/util/tensor_checks.h"

namespace m3vs::model {
namespace {

struct Offset {
  int64_t dx, dy;
};
constexpr Offset kRight{1, 0}, kLeft{-1, 0}, kDown{0, 1}, kUp{0, -1};
constexpr Offset kDownRight{1, 1}, kDownLeft{-1, 1}, kUpLeft{-1, -1}, kUpRight{1, -1};
constexpr std::array<Offset, 8> kNeighbours = {
    kRight, kDownRight, kDown, kDownLeft, kLeft, kUpLeft, kUp, kUpRight};
// Pairs (a, b) whose cross product v_a x v_b points toward the camera on a facing surface.
constexpr std::array<std::pair<Offset, Offset>, 8> kPairs = {{
    {kDown, kRight},
    {kLeft, kDown},
    {kUp, kLeft},
    {kRight, kUp},
    {kDownLeft, kDownRight},
    {kUpLeft, kDownLeft},
    {kUpRight, kUpLeft},
    {kDownRight, kUpRight},
}};

constexpr double kMinDenominator = 1e-3;

// x (B, C, H, W) zero-padded by one pixel: (B, C, H+2, W+2).
at::Tensor Pad1(const at::Tensor& x) { return at::constant_pad_nd(x, {1, 1, 1, 1}); }

// The value at the neighbour (q + offset) for every pixel q, from a padded map.
at::Tensor Shift(const at::Tensor& padded, Offset o, int64_t h, int64_t w) {
  return padded.narrow(2, 1 + o.dy, h).narrow(3, 1 + o.dx, w);
}

void CheckDepthAndK(const at::Tensor& depth, const at::Tensor& intrinsics) {
  CheckShape(depth, {kAnyDim, kAnyDim, kAnyDim}, "depth");
  CheckFloating(depth, "depth");
  CheckShape(intrinsics, {depth.size(0), 3, 3}, "intrinsics");
}

}  // namespace

at::Tensor DepthToNormals(const at::Tensor& depth, const at::Tensor& intrinsics) {
  CheckDepthAndK(depth, intrinsics);
  const int64_t h = depth.size(1), w = depth.size(2);
  auto points = geometry::DepthToCameraPoints(depth, intrinsics.to(depth.dtype()));  // (B,3,H,W)
  auto valid = (depth > 0).to(depth.dtype()).unsqueeze(1);                           // (B,1,H,W)
  auto points_p = Pad1(points), valid_p = Pad1(valid);
  auto vec = [&](Offset o) {
    return (Shift(points_p, o, h, w) - points) * Shift(valid_p, o, h, w);
  };
  at::Tensor sum;
  for (const auto& [a, b] : kPairs) {
    auto n = at::linalg_cross(vec(a), vec(b), /*dim=*/1);
    sum = sum.defined() ? sum + n : n;
  }
  sum = sum * valid;
  // Normalise; eps keeps the gradient finite where the sum vanishes (the normal is then 0).
  auto norm = sum.pow(2).sum(1, /*keepdim=*/true).add(1e-20).sqrt();
  return sum / norm.clamp_min(1e-12);
}

at::Tensor NormalsToDepth(const at::Tensor& depth,
                          const at::Tensor& normals,
                          const at::Tensor& intrinsics,
                          const at::Tensor& image,
                          double alpha1) {
  CheckDepthAndK(depth, intrinsics);
  const int64_t b = depth.size(0), h = depth.size(1), w = depth.size(2);
  CheckShape(normals, {b, 3, h, w}, "normals");
  CheckShape(image, {b, 3, h, w}, "image");
  CheckArg(alpha1 >= 0, "NormalsToDepth: alpha1 must be >= 0");
  const auto dtype = depth.scalar_type();
  auto n = normals.to(dtype);
  auto points = geometry::DepthToCameraPoints(depth, intrinsics.to(dtype));  // (B, 3, H, W)
  auto rays = geometry::DepthToCameraPoints(at::ones_like(depth), intrinsics.to(dtype));
  auto plane_offset = (n * points).sum(1, /*keepdim=*/true);  // n(c) . P(c): (B, 1, H, W)
  auto has_normal =
      ((n.detach().abs().sum(1, /*keepdim=*/true) > 0) & (depth.unsqueeze(1) > 0)).to(dtype);
  auto n_p = Pad1(n), offset_p = Pad1(plane_offset), ok_p = Pad1(has_normal);
  auto img = image.to(dtype), img_p = Pad1(img);

  at::Tensor weighted_sum = at::zeros_like(depth), weight_sum = at::zeros_like(depth);
  for (const Offset& o : kNeighbours) {
    auto denominator = (Shift(n_p, o, h, w) * rays).sum(1);  // n(c) . r(q): (B, H, W)
    auto usable = Shift(ok_p, o, h, w).squeeze(1).detach() > 0;
    usable = usable & (denominator.detach().abs() >= kMinDenominator);
    auto safe_denominator = at::where(usable, denominator, at::ones_like(denominator));
    auto predicted = Shift(offset_p, o, h, w).squeeze(1) / safe_denominator;
    usable = usable & (predicted.detach() > 0);
    auto gradient = (Shift(img_p, o, h, w) - img).abs().mean(1);  // (B, H, W)
    auto weight = at::exp(-alpha1 * gradient) * usable.to(dtype);
    weighted_sum = weighted_sum + weight * at::where(usable, predicted, at::zeros_like(predicted));
    weight_sum = weight_sum + weight;
  }
  auto any = weight_sum > 0;
  return at::where(
      any, weighted_sum / at::where(any, weight_sum, at::ones_like(weight_sum)), depth);
}

}  // namespace m3vs::model
