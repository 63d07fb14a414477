#include "m3vs/geometry/camera.h"

#include <ATen/ATen.h>

#include "m3vs/util/errors.h"
#include "m3vs/util/tensor_checks.h"

namespace m3vs::geometry {
namespace {

void CheckMatrix(const at::Tensor& m, int64_t n, const char* name) {
  CheckDefined(m, name);
  CheckFloating(m, name);
  CheckArg(m.dim() >= 2 && m.size(-1) == n && m.size(-2) == n,
           std::string(name) + ": expected shape (..., " + std::to_string(n) + ", " +
               std::to_string(n) + ")");
}

}  // namespace

at::Tensor ScaleIntrinsics(const at::Tensor& intrinsics, double scale_x, double scale_y) {
  CheckMatrix(intrinsics, 3, "intrinsics");
  CheckArg(scale_x > 0 && scale_y > 0, "ScaleIntrinsics: scales must be positive");
  auto scale = at::ones({3, 1}, intrinsics.options());
  scale[0] = scale_x;
  scale[1] = scale_y;
  return intrinsics * scale;  // broadcast over (..., 3, 3): new tensor
}

at::Tensor ScaleIntrinsics(const at::Tensor& intrinsics, double scale) {
  return ScaleIntrinsics(intrinsics, scale, scale);
}

at::Tensor CropIntrinsics(const at::Tensor& intrinsics, double left, double top) {
  CheckMatrix(intrinsics, 3, "intrinsics");
  auto shift = at::zeros({3, 3}, intrinsics.options());
  shift[0][2] = -left;
  shift[1][2] = -top;
  // K[0,2] -= left * K[2,2] (K[2,2] is 1 for a proper K).
  return intrinsics + shift * intrinsics.select(-2, 2).select(-1, 2).unsqueeze(-1).unsqueeze(-1);
}

at::Tensor InvertRigid(const at::Tensor& transform) {
  CheckMatrix(transform, 4, "transform");
  auto rotation = transform.narrow(-2, 0, 3).narrow(-1, 0, 3);     // (..., 3, 3)
  auto translation = transform.narrow(-2, 0, 3).narrow(-1, 3, 1);  // (..., 3, 1)
  auto rotation_t = rotation.transpose(-1, -2);
  auto out = at::zeros_like(transform);
  out.narrow(-2, 0, 3).narrow(-1, 0, 3).copy_(rotation_t);
  out.narrow(-2, 0, 3).narrow(-1, 3, 1).copy_(-at::matmul(rotation_t, translation));
  out.select(-2, 3).select(-1, 3).fill_(1);
  return out;
}

at::Tensor RelativeTransform(const at::Tensor& target_from_world,
                             const at::Tensor& source_from_world) {
  return at::matmul(target_from_world, InvertRigid(source_from_world));
}

}  // namespace m3vs::geometry
