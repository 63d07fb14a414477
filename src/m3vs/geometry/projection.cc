#include "m3vs/geometry/projection.h"

#include <ATen/ATen.h>

#include <string>

#include "m3vs/geometry/camera.h"
#include "m3vs/util/errors.h"
#include "m3vs/util/tensor_checks.h"

namespace m3vs::geometry {

PixelWindow PixelWindow::Resolve(int64_t grid_height, int64_t grid_width) const {
  PixelWindow w = *this;
  if (w.width <= 0) w.width = grid_width - w.x0;
  if (w.height <= 0) w.height = grid_height - w.y0;
  CheckArg(w.x0 >= 0 && w.y0 >= 0 && w.width > 0 && w.height > 0 && w.x0 + w.width <= grid_width &&
               w.y0 + w.height <= grid_height,
           "PixelWindow (x0 " + std::to_string(x0) + ", y0 " + std::to_string(y0) + ", " +
               std::to_string(width) + "x" + std::to_string(height) + ") does not fit a " +
               std::to_string(grid_width) + "x" + std::to_string(grid_height) + " grid");
  return w;
}

at::Tensor PixelGrid(const PixelWindow& window, const at::TensorOptions& options) {
  CheckArg(window.width > 0 && window.height > 0, "PixelGrid: window must have a size");
  auto ys = at::arange(window.y0, window.y0 + window.height, options);
  auto xs = at::arange(window.x0, window.x0 + window.width, options);
  auto y = ys.view({-1, 1}).expand({window.height, window.width}).reshape({-1});
  auto x = xs.view({1, -1}).expand({window.height, window.width}).reshape({-1});
  return at::stack({x, y, at::ones_like(x)}, 0);  // (3, H*W)
}

at::Tensor DepthToCameraPoints(const at::Tensor& depth,
                               const at::Tensor& intrinsics,
                               const PixelWindow& window) {
  CheckShape(depth, {kAnyDim, kAnyDim, kAnyDim}, "depth");
  CheckFloating(depth, "depth");
  const int64_t b = depth.size(0), h = depth.size(1), w = depth.size(2);
  CheckShape(intrinsics, {b, 3, 3}, "intrinsics");
  CheckSameDevice(depth, intrinsics, "intrinsics");
  PixelWindow win = window;
  win.width = w;
  win.height = h;
  auto grid = PixelGrid(win, depth.options());                             // (3, HW)
  auto rays = at::matmul(Inverse3x3(intrinsics.to(depth.dtype())), grid);  // (B, 3, HW)
  return (rays * depth.reshape({b, 1, h * w})).view({b, 3, h, w});
}

at::Tensor DepthToWorldPoints(const at::Tensor& depth,
                              const at::Tensor& intrinsics,
                              const at::Tensor& cam_from_world) {
  auto points = DepthToCameraPoints(depth, intrinsics);  // (B, 3, H, W)
  const int64_t b = depth.size(0), h = depth.size(1), w = depth.size(2);
  CheckShape(cam_from_world, {b, 4, 4}, "cam_from_world");
  auto world_from_cam = InvertRigid(cam_from_world.to(depth.dtype()));
  return TransformPoints(world_from_cam, points.view({b, 3, h * w})).view({b, 3, h, w});
}

at::Tensor TransformPoints(const at::Tensor& transform, const at::Tensor& points) {
  CheckShape(points, {kAnyDim, 3, kAnyDim}, "points");
  CheckShape(transform, {points.size(0), 4, 4}, "transform");
  auto t = transform.to(points.dtype());
  auto rotation = t.narrow(1, 0, 3).narrow(2, 0, 3);
  auto translation = t.narrow(1, 0, 3).narrow(2, 3, 1);
  return at::matmul(rotation, points) + translation;
}

Projection ProjectPoints(const at::Tensor& points, const at::Tensor& intrinsics) {
  CheckShape(points, {kAnyDim, 3, kAnyDim}, "points");
  CheckShape(intrinsics, {points.size(0), 3, 3}, "intrinsics");
  auto p = at::matmul(intrinsics.to(points.dtype()), points);  // (B, 3, N)
  auto z = p.select(1, 2);
  auto safe_z = at::clamp_min(z, kMinDepth);
  Projection out;
  out.pixels = p.narrow(1, 0, 2) / safe_z.unsqueeze(1);
  out.z = z;
  return out;
}

}  // namespace m3vs::geometry
