// Batched projection and back-projection (conventions in m3vs/geometry/camera.h).
#pragma once

#include <ATen/core/Tensor.h>

#include <cstdint>

namespace m3vs::geometry {

// A rectangle of the reference pixel grid: columns [x0, x0 + width), rows [y0, y0 + height).
// width/height <= 0 mean "up to the full grid" (resolved by Resolve()).
struct PixelWindow {
  int64_t x0 = 0;
  int64_t y0 = 0;
  int64_t width = 0;
  int64_t height = 0;
  // The window with non-positive sizes replaced by the rest of a (height, width) grid; throws
  // InvalidArgument if it does not fit inside the grid.
  PixelWindow Resolve(int64_t grid_height, int64_t grid_width) const;
};

// Homogeneous pixel coordinates (x, y, 1) of a window, row-major: (3, height * width).
at::Tensor PixelGrid(const PixelWindow& window, const at::TensorOptions& options);

// Camera-frame points of a depth map: P = depth * K^-1 (x, y, 1).
//   depth (B, H, W), intrinsics (B, 3, 3) at the depth map's resolution -> (B, 3, H, W).
// Differentiable in depth and K. `window` places the depth map inside a larger pixel grid
// (its x0, y0 are added to the pixel coordinates); sizes are taken from depth.
at::Tensor DepthToCameraPoints(const at::Tensor& depth,
                               const at::Tensor& intrinsics,
                               const PixelWindow& window = {});

// World-frame points: world_from_cam * P.  cam_from_world (B, 4, 4) -> (B, 3, H, W).
at::Tensor DepthToWorldPoints(const at::Tensor& depth,
                              const at::Tensor& intrinsics,
                              const at::Tensor& cam_from_world);

// Applies a rigid/projective 4x4 transform (B, 4, 4) to points (B, 3, N) -> (B, 3, N).
at::Tensor TransformPoints(const at::Tensor& transform, const at::Tensor& points);

struct Projection {
  at::Tensor pixels;  // (B, 2, N) pixel coordinates (x, y)
  at::Tensor z;       // (B, N) depth in the projecting camera
};
// Projects camera-frame points (B, 3, N) with K (B, 3, 3). Points with z <= kMinDepth get pixel
// coordinates computed with z clamped to kMinDepth (finite; callers mask them via `z`).
Projection ProjectPoints(const at::Tensor& points, const at::Tensor& intrinsics);

// Smallest depth treated as "in front of the camera".
constexpr double kMinDepth = 1e-6;

}  // namespace m3vs::geometry
