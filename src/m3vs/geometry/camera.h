// Pinhole camera helpers on batched tensors.
//
// Conventions used by every m3vs module (they are the release's, see docs/model.md):
// - Intrinsics K (..., 3, 3) map camera coordinates to pixels whose integer coordinates (x, y) are
//   the pixel indices (column, row): no +0.5 offset. Scaling an image by s therefore scales the
//   first two rows of K by s (fx, fy, cx, cy, skew all times s), e.g. K/4 for the 1/4 feature grid.
// - Extrinsics E (..., 4, 4) are cam_from_world [R | t; 0 0 0 1] (world-to-camera).
// - Camera frame: x right, y down, z forward. Depth is the camera z coordinate.
// Every helper returns a new tensor; none mutates its inputs (the release's in-place K scaling
// caused its issues #5/#9, docs/model.md).
#pragma once

#include <ATen/core/Tensor.h>

namespace m3vs::geometry {

// Returns a copy of K (..., 3, 3) with rows 0 and 1 multiplied by `scale_x` and `scale_y`.
at::Tensor ScaleIntrinsics(const at::Tensor& intrinsics, double scale_x, double scale_y);
// Same with one scale for both axes (0.25 for the 1/4 feature grid, 2 for a 2x upsampled map).
at::Tensor ScaleIntrinsics(const at::Tensor& intrinsics, double scale);

// Returns a copy of K (..., 3, 3) for an image cropped by `left` columns and `top` rows
// (cx -= left, cy -= top).
at::Tensor CropIntrinsics(const at::Tensor& intrinsics, double left, double top);

// Inverses of batched small matrices by cofactors, (..., 3, 3) and (..., 4, 4), for cameras:
// intrinsics, and extrinsics as blocks [A b; c d] with A invertible (a rotation or K R), which
// need not be rigid. Differentiable, any device. at::inverse runs a batched LU solve (LAPACK on
// the CPU), whose fixed cost is many times these few element-wise ops.
at::Tensor Inverse3x3(const at::Tensor& m);
at::Tensor Inverse4x4(const at::Tensor& m);

// Inverse of a batched rigid transform (..., 4, 4) [R t; 0 1] -> [R^T, -R^T t; 0 1]. Exact for
// rigid transforms (no general matrix inverse).
at::Tensor InvertRigid(const at::Tensor& transform);

// How RelativeTransform inverts source_from_world: kRigid by InvertRigid (exact for a rigid
// transform), kGeneral by Inverse4x4. The loss takes kGeneral (in double): cam.txt rotations are
// orthonormal only to their printed digits, and the release inverts them in full (docs/loss.md).
enum class TransformInverse { kRigid, kGeneral };

// target_from_source = target_from_world * inverse(source_from_world), both (..., 4, 4).
at::Tensor RelativeTransform(const at::Tensor& target_from_world,
                             const at::Tensor& source_from_world,
                             TransformInverse inverse = TransformInverse::kRigid);

}  // namespace m3vs::geometry
