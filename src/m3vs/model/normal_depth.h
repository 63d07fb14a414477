// Normal-depth consistency (paper §3.2, docs/model.md): normals from the depth map's
// 3-D points, then a depth refined by propagating each neighbour's tangent plane.
//
// This is the paper's version, not the release's (see docs/model.md):
// - normals average 8 cross products (4 axis-aligned and 4 diagonal neighbour pairs), not 4;
// - the refined depth combines the 8 neighbour-plane predictions with their own, correct
//   denominators and normalised edge-aware weights exp(-alpha1 * mean_c |I(q) - I(neighbour)|);
//   the release's aliasing collapses them to one upper-left prediction.
// Everything is differentiable in depth (and normals).
#pragma once

#include <ATen/core/Tensor.h>

#include <string>

namespace m3vs::model {

// Which normal-depth refinement the model computes (model.normal_depth_variant).
enum class NormalDepthVariant {
  kPaper,    // DepthToNormals + NormalsToDepth below (the paper's Eqs. 3-7). Default.
  kRelease,  // The released code as it runs (DepthToNormalsRelease + NormalsToDepthRelease).
};
std::string ToString(NormalDepthVariant v);                           // "paper", "release"
NormalDepthVariant ParseNormalDepthVariant(const std::string& name);  // InvalidArgument otherwise

// Camera-frame unit normals of a depth map.
//   depth (B, H, W) (> 0 where valid), intrinsics (B, 3, 3) at the depth map's resolution
//   -> (B, 3, H, W) float, unit length, oriented toward the camera (n_z < 0 for a surface that
//   faces it: a fronto-parallel plane gives (0, 0, -1), as in the release).
// With P the point map and v_k = P(neighbour k) - P(centre), the 8 pairs (a, b) contribute
// v_a x v_b:  axis   (down, right), (left, down), (up, left), (right, up)
//             diagonal (down-left, down-right), (up-left, down-left), (up-right, up-left),
//                      (down-right, up-right)
// (right = +x column, down = +y row). Their sum (the paper's mean, Eq. 3) is normalised. A
// neighbour outside the image or with depth <= 0 contributes a zero vector, so border pixels use
// the pairs they have; pixels with no usable pair (or depth <= 0) get the zero vector.
at::Tensor DepthToNormals(const at::Tensor& depth, const at::Tensor& intrinsics);

// Depth refined from normals (paper Eqs. 4-7).
//   depth (B, H, W), normals (B, 3, H, W) from DepthToNormals, intrinsics (B, 3, 3),
//   image (B, 3, H, W) in [0, 1] at the depth resolution, alpha1 >= 0 (paper: 0.1)
//   -> (B, H, W).
// For each pixel q and each of its 8 neighbours c: the plane through P(c) with normal n(c) meets
// the ray of q at depth  z_c(q) = (n(c) . P(c)) / (n(c) . K^-1 (q, 1)).  The refined depth is
// sum_c w_c z_c(q) / sum_c w_c with w_c = exp(-alpha1 * mean_rgb |I(q) - I(c)|). Neighbours
// outside the image, with a zero normal, |n(c) . K^-1 q| < 1e-3 or z_c(q) <= 0 get weight 0;
// a pixel with no usable neighbour keeps its input depth.
at::Tensor NormalsToDepth(const at::Tensor& depth,
                          const at::Tensor& normals,
                          const at::Tensor& intrinsics,
                          const at::Tensor& image,
                          double alpha1 = 0.1);

// The release's compute_normal_by_depth (docs/model.md): with the point map P and the
// interior differences dx0 = C - L, dx1 = C - R, dy0 = U - C, dy1 = D - C, d(x0y0) = UL - C,
// d(x0y1) = C - DL, d(x1y0) = UR - C, d(x1y1) = C - DR, n = normalize(sum of the 4 normalised
// cross products dx1 x dy1, dx0 x dy0, d(x0y1) x d(x0y0), d(x1y0) x d(x1y1)) (normalize: / max(|v|,
// 1e-12)); border pixels get 0. depth (B, H, W), intrinsics (B, 3, 3) -> (B, 3, H, W).
at::Tensor DepthToNormalsRelease(const at::Tensor& depth, const at::Tensor& intrinsics);

// The release's compute_depth_by_normal as it runs (docs/model.md): each interior centre
// c predicts the depth of its 8 neighbours q from its tangent plane, z = d_c (n_c . r(c)) /
// (n_c . r(q)) (r(p) = ((x - cx)/fx, (y - cy)/fy, 1); an exact 0 denominator gets +1e-3; the
// x1 / y1 predictions use the y0 denominator), and the predictions are written, in the order x0,
// y0, x1, y1, x0y0, x1y0, x0y1, x1y1, into ONE copy of the depth (the release's aliasing). Its
// edge-aware weights then cancel, so the result is that map: inside, the upper-left neighbour's
// plane; rows 0-1 the lower-left's, columns 0-1 the upper-right's, the 2x2 corner the lower-
// right's. The image does not matter. depth (B, H, W), normals (B, 3, H, W) from
// DepthToNormalsRelease, intrinsics (B, 3, 3) -> (B, H, W).
at::Tensor NormalsToDepthRelease(const at::Tensor& depth,
                                 const at::Tensor& normals,
                                 const at::Tensor& intrinsics);

}  // namespace m3vs::model
