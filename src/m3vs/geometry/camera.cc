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

at::Tensor Inverse3x3(const at::Tensor& m) {
  CheckMatrix(m, 3, "matrix");
  auto e = [&](int64_t i, int64_t j) { return m.select(-2, i).select(-1, j); };
  // Cofactors C_ij; inverse = C^T / det.
  auto cof = [&](int64_t i0, int64_t i1, int64_t j0, int64_t j1) {
    return e(i0, j0) * e(i1, j1) - e(i0, j1) * e(i1, j0);
  };
  const auto c00 = cof(1, 2, 1, 2), c01 = -cof(1, 2, 0, 2), c02 = cof(1, 2, 0, 1);
  const auto c10 = -cof(0, 2, 1, 2), c11 = cof(0, 2, 0, 2), c12 = -cof(0, 2, 0, 1);
  const auto c20 = cof(0, 1, 1, 2), c21 = -cof(0, 1, 0, 2), c22 = cof(0, 1, 0, 1);
  const auto det = e(0, 0) * c00 + e(0, 1) * c01 + e(0, 2) * c02;
  auto adj = at::stack({c00, c10, c20, c01, c11, c21, c02, c12, c22}, -1);
  return (adj / det.unsqueeze(-1)).view(m.sizes());
}

at::Tensor Inverse4x4(const at::Tensor& m) {
  CheckMatrix(m, 4, "matrix");
  // Schur complement of the top-left block: s = d - c A^-1 b (a scalar per matrix).
  const auto a = m.narrow(-2, 0, 3).narrow(-1, 0, 3), b = m.narrow(-2, 0, 3).narrow(-1, 3, 1);
  const auto c = m.narrow(-2, 3, 1).narrow(-1, 0, 3), d = m.narrow(-2, 3, 1).narrow(-1, 3, 1);
  const auto ai = Inverse3x3(a);
  const auto ai_b = at::matmul(ai, b), c_ai = at::matmul(c, ai);  // (..., 3, 1), (..., 1, 3)
  const auto s_inv = 1.0 / (d - at::matmul(c, ai_b));             // (..., 1, 1)
  const auto top = at::cat({ai + at::matmul(ai_b * s_inv, c_ai), -ai_b * s_inv}, -1);
  const auto bottom = at::cat({-s_inv * c_ai, s_inv}, -1);
  return at::cat({top, bottom}, -2);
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
                             const at::Tensor& source_from_world,
                             TransformInverse inverse) {
  const auto world_from_source = inverse == TransformInverse::kRigid
                                     ? InvertRigid(source_from_world)
                                     : Inverse4x4(source_from_world);
  return at::matmul(target_from_world, world_from_source);
}

}  // namespace m3vs::geometry
