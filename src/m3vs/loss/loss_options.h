// Options of the M3VSNet multi-metric loss (paper sec. 3.3 and 4.1.1). Defaults are the paper's;
// every place where the released code differs has an option that reproduces the release and a
// comment naming the difference (docs/loss.md has the full table and the JSON keys).
#pragma once

#include <string>
#include <vector>

namespace m3vs::loss {

// Per-element penalty of a difference d.
enum class Penalty {
  kL1,        // |d|, the paper's "L1" (mean absolute difference over valid elements).
  kSmoothL1,  // PyTorch SmoothL1 with beta = 1: 0.5 d^2 if |d| < 1 else |d| - 0.5. The release
              // uses it for colours in [0, 1], where it always equals 0.5 d^2 (half an MSE).
};

// Which full-resolution image pixel gives the colour of 1/4-grid pixel (u, v).
enum class ColourGrid {
  kOffset0,         // Pixel (4u, 4v): the ray of K/4 at (u, v) is exactly the ray of K at
                    // (4u, 4v) under the integer-pixel-centre convention, so colour, depth and
                    // warp all agree. Default.
  kReleaseOffset1,  // Pixel (4u + 1, 4v + 1) (the release's imgs[..., 1::4, 1::4]) but still
                    // warped with K/4: a quarter of a grid pixel off, as in the release.
};

// How the 1/4-grid depth is resampled to a VGG layer's resolution.
enum class DepthResampling {
  kAligned,  // Layer pixel j takes the depth at grid coordinate j * stride / 4 (bilinear, border
             // clamped): the same integer-pixel-centre convention as the scaled intrinsics.
  kRelease,  // F.interpolate(bilinear, align_corners=False, scale 2 or 1/2), as in the release.
};

// Which elements the photo, SSIM and feature terms average over.
enum class ValidMask {
  kGeometric,  // Reference pixels with depth > min_depth that project inside the source and in
               // front of it, all channels (paper). Default.
  kRelease,    // The release: every element whose sampled source value is > 0, per channel
               // (colour or VGG activation), with no geometric test. Zero padding outside the
               // source drops out, and so does an exactly-black colour or zero activation.
               // Gradient term: the first element of each pair (the release's m[..., :-1]).
};

// SSIM variant.
enum class SsimMode {
  kWindowed,      // 2-D windowed SSIM whose local statistics are weighted by the valid mask
                  // (normalised convolution), term = mean over valid pixels of (1 - S) / 2 (paper).
  kReleaseStrip,  // The release: valid values flattened into a 1 x N strip, 2-D window applied to
                  // the strip, term = 1 - mean(S) (no /2). Only for reproducing its numbers.
};

enum class SsimWindow {
  kGaussian11,  // 11 x 11 Gaussian, sigma = 1.5 (Wang et al. 2004; the release's window). Default.
  kBox3,        // 3 x 3 uniform window (Monodepth / unsup_mvs style).
};

// Photometric term L_photo = mean|I_ref - I'_src| + (gradient) mean|dI_ref - dI'_src| ("B" + "G").
struct PhotoOptions {
  bool enabled = true;
  double weight = 0.8;             // lambda_1
  Penalty penalty = Penalty::kL1;  // colour difference; release: kSmoothL1
  bool gradient_enabled = true;    // the "G" term (image-gradient consistency)
  double gradient_weight = 1.0;    // weight of the G term inside L_photo (release: 1, L1)
};

struct SsimOptions {
  bool enabled = true;
  double weight = 0.2;  // lambda_2
  SsimMode mode = SsimMode::kWindowed;
  SsimWindow window = SsimWindow::kGaussian11;
  double c1 = 0.01 * 0.01;  // (0.01 L)^2 with L = 1
  double c2 = 0.03 * 0.03;  // (0.03 L)^2
};

// Edge-aware smoothness of the refined depth, computed once on the reference view.
struct SmoothOptions {
  bool enabled = true;
  double weight = 0.067;            // lambda_3 (paper); the release's total uses 0.0067
  double alpha_first = 0.5;         // alpha_2 in exp(-alpha_2 |grad I|) |grad Z| (release: 1)
  double alpha_second = 0.5;        // alpha_3 in exp(-alpha_3 |grad^2 I|) |grad^2 Z| (release: 1)
  double first_order_weight = 1.0;  // relative weights of the two orders (paper and release: 1)
  double second_order_weight = 1.0;
};

// One VGG16 layer of the feature-wise loss.
struct FeatureLayer {
  int index = 15;       // torchvision features[index], post-ReLU: 8, 15, 22 or 29
  double weight = 0.8;  // beta
};

struct FeatureOptions {
  bool enabled = true;
  // Paper: layers 8, 15, 22 (1/2, 1/4, 1/8 of the image) with beta = 0.2, 0.8, 0.4.
  std::vector<FeatureLayer> layers = {{8, 0.2}, {15, 0.8}, {22, 0.4}};
  Penalty penalty = Penalty::kL1;  // release: kSmoothL1 (features are not in [0, 1])
  DepthResampling depth_resampling = DepthResampling::kAligned;
  // Reproduce the release's bug: layer 22 (1/8) is warped with the 1/4-grid intrinsics K/4
  // instead of K/8 (in-place aliasing). Every layer uses its own scale when false.
  bool release_layer22_intrinsics = false;
};

// Supervised MVSNet loss on ground-truth depth (mean over the GT mask).
struct SupervisedOptions {
  bool enabled = false;
  double weight = 1.0;
  Penalty penalty = Penalty::kL1;  // MVSNet paper: L1; MVSNet_pytorch: kSmoothL1
};

// L = gamma_pixel * (l1 photo + l2 SSIM + l3 smooth) + gamma_feature * sum_l beta_l L_F_l
//     + supervised.weight * L_supervised. Photo, SSIM and feature terms are summed over the
// source views (paper and release); smoothness is computed once.
struct LossOptions {
  double gamma_pixel = 1.0;    // gamma_1
  double gamma_feature = 1.0;  // gamma_2
  PhotoOptions photo;
  SsimOptions ssim;
  SmoothOptions smooth;
  FeatureOptions feature;
  SupervisedOptions supervised;
  ColourGrid colour_grid = ColourGrid::kOffset0;
  ValidMask valid_mask = ValidMask::kGeometric;
  double min_depth = 1e-6;  // depth (reference and projected source z) must exceed this

  // The options that reproduce the released code's loss (SmoothL1 photo and features, 0.0067
  // smoothness with alpha 1, strip SSIM, offset-1 colour, layer-22 intrinsics bug, "sampled
  // value > 0" masks). Which depth it sees is the trainer's train.loss_depth (release: initial).
  static LossOptions Release();

  // Distinct VGG layer indices the enabled feature term needs (empty if disabled), ascending.
  std::vector<int> RequiredVggLayers() const;

  void Check() const;  // throws InvalidArgument
  std::string ToString() const;
};

std::string ToString(Penalty p);          // "l1", "smooth_l1"
std::string ToString(ColourGrid g);       // "offset0", "release_offset1"
std::string ToString(DepthResampling r);  // "aligned", "release"
std::string ToString(SsimMode m);         // "windowed", "release_strip"
std::string ToString(SsimWindow w);       // "gaussian11", "box3"
std::string ToString(ValidMask m);        // "geometric", "release"

}  // namespace m3vs::loss
