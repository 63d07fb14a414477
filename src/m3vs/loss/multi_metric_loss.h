// The M3VSNet multi-metric loss (paper sec. 3.3): pixel-wise (photometric + gradient, SSIM,
// edge-aware smoothness) and feature-wise (VGG16 layers 8/15/22) terms, each source view inverse-
// warped into the reference through the refined depth; plus MVSNet's supervised depth loss.
//
// Conventions (docs/loss.md): depth lives on the 1/4 grid of the input images; 1/4-grid pixel
// (u, v) is image pixel (4u, 4v) (K/4, integer pixel centres), so its colour is sampled there
// (ColourGrid::kOffset0; the release samples (4u + 1, 4v + 1)). A VGG layer of stride s is warped
// with K / s and the depth resampled to its grid. Only reference pixels with positive depth that
// project inside the source (and in front of it) count; each term is a mean over those pixels and
// the photo, SSIM and feature terms are summed over the source views.
#pragma once

#include <ATen/core/Tensor.h>

#include <string>
#include <utility>
#include <vector>

#include "m3vs/loss/loss_options.h"
#include "m3vs/loss/vgg16.h"

namespace m3vs::loss {

struct LossInputs {
  at::Tensor images;      // (B, V, 3, H, W) float32 in [0, 1]; view 0 is the reference
  at::Tensor intrinsics;  // (B, V, 3, 3) float32, K at the image resolution (H, W)
  at::Tensor extrinsics;  // (B, V, 4, 4) float32, world -> camera (cam_from_world)
  at::Tensor depth;       // (B, H / 4, W / 4) float32, refined reference depth (with gradients)
  // VGG features of all V views (ComputeVggFeatures, no gradients); needed iff the feature term
  // is enabled. Not owned.
  const VggFeatures* features = nullptr;
  at::Tensor depth_gt;       // (B, H / 4, W / 4) float32, for the supervised term only
  at::Tensor depth_gt_mask;  // (B, H / 4, W / 4) bool or {0, 1}; undefined: depth_gt > 0
};

// Every term as a () float32 tensor on the inputs' device; disabled terms are 0. Sums over the
// V - 1 source views are already taken; the weights are applied only in `pixel`, `feature` and
// `total`.
struct LossResult {
  at::Tensor total;           // gamma_pixel * pixel + gamma_feature * feature + w_sup * supervised
  at::Tensor pixel;           // l1 * photo + l2 * ssim + l3 * smooth
  at::Tensor photo;           // photo_colour + gradient_weight * photo_gradient
  at::Tensor photo_colour;    // the "B" term
  at::Tensor photo_gradient;  // the "G" term (unweighted)
  at::Tensor ssim;
  at::Tensor smooth;  // first_order_weight * smooth_first + second_order_weight * ...
  at::Tensor smooth_first;
  at::Tensor smooth_second;
  at::Tensor feature;                         // sum_l beta_l * feature_per_layer[l]
  std::vector<int> feature_layers;            // VGG indices, in the options' order
  std::vector<at::Tensor> feature_per_layer;  // unweighted L_F of each layer
  at::Tensor supervised;
  at::Tensor valid_fraction;  // mean over sources of the fraction of valid 1/4-grid pixels
                              // (computed with the photo/SSIM terms; 0 if both are off)

  // ("total", value), ("pixel", ...), ..., ("feature_8", ...) for logging (synchronises).
  std::vector<std::pair<std::string, double>> Scalars() const;
};

class MultiMetricLoss {
 public:
  explicit MultiMetricLoss(LossOptions options);  // options.Check()

  // Throws InvalidArgument on inconsistent shapes (H, W must be multiples of 4 and of every
  // requested VGG stride) or missing features / GT depth for enabled terms.
  LossResult Compute(const LossInputs& inputs) const;

  const LossOptions& options() const { return options_; }

 private:
  const LossOptions options_;
};

// Colours at the 1/4 grid: (B, V, 3, H, W) -> (B, V, 3, H / 4, W / 4), image pixel
// (4u + o, 4v + o) with o = 0 (kOffset0) or 1 (kReleaseOffset1).
at::Tensor ColourAtGrid(const at::Tensor& images, ColourGrid grid);

// Mean over the mask of penalty(depth - depth_gt). depth, depth_gt (B, h, w); mask (B, h, w)
// bool or {0, 1} float. 0 when the mask is empty.
at::Tensor SupervisedDepthLoss(const at::Tensor& depth,
                               const at::Tensor& depth_gt,
                               const at::Tensor& mask,
                               Penalty penalty);

}  // namespace m3vs::loss
