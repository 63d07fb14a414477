#include "m3vs/loss/multi_metric_loss.h"

#include <ATen/ATen.h>

#include <utility>
#include <vector>

#include "m3vs/geometry/camera.h"
#include "m3vs/geometry/homography_warp.h"
#include "m3vs/loss/pixel_loss.h"
#include "m3vs/loss/pixel_sampler.h"
#include "m3vs/loss/reproject.h"
#include "m3vs/util/errors.h"
#include "m3vs/util/tensor_checks.h"

namespace m3vs::loss {
namespace {

constexpr int kGridStride = 4;  // the depth map is at 1/4 of the image resolution

at::Tensor Zero(const at::Tensor& like) { return at::zeros({}, like.options()); }

// Depth (B, h, w) on the 1/4 grid -> (B, out_h, out_w) on the grid of a VGG layer of `stride`.
at::Tensor DepthAtLayer(
    const at::Tensor& depth, int stride, int64_t out_h, int64_t out_w, DepthResampling mode) {
  if (stride == kGridStride) return depth;
  const auto d = depth.unsqueeze(1);
  at::Tensor r;
  if (mode == DepthResampling::kAligned) {
    r = ResampleAligned(d, out_h, out_w, static_cast<double>(stride) / kGridStride);
  } else {
    const std::vector<int64_t> size = {out_h, out_w};
    r = at::upsample_bilinear2d(
        d, at::IntArrayRef(size), /*align_corners=*/false, c10::nullopt, c10::nullopt);
  }
  return r.squeeze(1);
}

// The mask the terms average over: per pixel from the geometry, or (the release) per element
// where the sampled value is > 0. No gradient flows through either.
at::Tensor ValidOf(const geometry::DepthWarp& warp, const at::Tensor& warped, ValidMask rule) {
  if (rule == ValidMask::kRelease) return (warped.detach() > 0).to(warped.dtype());
  return warp.valid.unsqueeze(1).to(warped.dtype());
}

// E_src E_ref^-1, inverted in full in double (as the release's torch.inverse), then rounded to
// the extrinsics' dtype: (B, 4, 4).
at::Tensor SourceFromReference(const at::Tensor& ref_extrinsics, const at::Tensor& src_extrinsics) {
  return geometry::RelativeTransform(src_extrinsics.to(at::kDouble),
                                     ref_extrinsics.to(at::kDouble),
                                     geometry::TransformInverse::kGeneral)
      .to(ref_extrinsics.scalar_type());
}

// What each VGG layer's term shares across the source views: the reference features in the
// depth's dtype (converted once, not once per source), the depth at the layer's scale and the
// intrinsics of that scale. On the CPU, every view's features channels-last instead, for the
// fused term (SampledPenaltySumCpu).
struct LayerInputs {
  at::Tensor ref, depth, k;  // (B, C, H / s, W / s), (B, H / s, W / s), (B, V, 3, 3)
  at::Tensor views;          // (B, V, H / s, W / s, C) where fused, else undefined
};

// One source view's feature term of one layer: the mean penalty of ref - warped source over the
// valid elements. maps (B, V, C, H / s, W / s) is the layer's features.
at::Tensor FeatureTerm(const LayerInputs& f,
                       const at::Tensor& maps,
                       int64_t src,
                       const geometry::DepthWarp& warp,
                       Penalty penalty,
                       ValidMask rule) {
  if (f.views.defined()) {
    const auto s = SampledPenaltySumCpu(f.views.select(1, 0),
                                        f.views.select(1, src),
                                        warp.pixels.select(-1, 0),
                                        warp.pixels.select(-1, 1),
                                        rule == ValidMask::kRelease ? at::Tensor() : warp.valid,
                                        penalty);
    return s.sum / s.count.clamp_min(1.0);
  }
  const auto warped = SampleWarped(maps.select(1, src).to(f.depth.dtype()), warp);
  return MaskedMean(ApplyPenalty(f.ref - warped, penalty), ValidOf(warp, warped, rule));
}

}  // namespace

std::vector<std::pair<std::string, double>> LossResult::Scalars() const {
  std::vector<std::pair<std::string, double>> s = {
      {"total", total.item<double>()},
      {"pixel", pixel.item<double>()},
      {"photo", photo.item<double>()},
      {"photo_colour", photo_colour.item<double>()},
      {"photo_gradient", photo_gradient.item<double>()},
      {"ssim", ssim.item<double>()},
      {"smooth", smooth.item<double>()},
      {"smooth_first", smooth_first.item<double>()},
      {"smooth_second", smooth_second.item<double>()},
      {"feature", feature.item<double>()},
  };
  for (size_t i = 0; i < feature_layers.size(); ++i) {
    s.emplace_back("feature_" + std::to_string(feature_layers[i]),
                   feature_per_layer[i].item<double>());
  }
  s.emplace_back("supervised", supervised.item<double>());
  s.emplace_back("valid_fraction", valid_fraction.item<double>());
  return s;
}

MultiMetricLoss::MultiMetricLoss(LossOptions options) : options_(std::move(options)) {
  options_.Check();
}

at::Tensor ColourAtGrid(const at::Tensor& images, ColourGrid grid) {
  CheckShape(images, {kAnyDim, kAnyDim, 3, kAnyDim, kAnyDim}, "images");
  const int64_t h = images.size(3);
  const int64_t w = images.size(4);
  CheckArg(h % kGridStride == 0 && w % kGridStride == 0,
           "loss: image height and width must be multiples of 4");
  const int64_t o = grid == ColourGrid::kOffset0 ? 0 : 1;
  return images.slice(3, o, h, kGridStride).slice(4, o, w, kGridStride);
}

at::Tensor SupervisedDepthLoss(const at::Tensor& depth,
                               const at::Tensor& depth_gt,
                               const at::Tensor& mask,
                               Penalty penalty) {
  CheckShape(depth, {kAnyDim, kAnyDim, kAnyDim}, "depth");
  CheckShape(depth_gt, {depth.size(0), depth.size(1), depth.size(2)}, "depth_gt");
  CheckShape(mask, {depth.size(0), depth.size(1), depth.size(2)}, "depth_gt_mask");
  const auto m = (mask.to(at::kFloat) > 0.5).to(depth.dtype()).unsqueeze(1);
  return MaskedMean(ApplyPenalty((depth - depth_gt).unsqueeze(1), penalty), m);
}

LossResult MultiMetricLoss::Compute(const LossInputs& in) const {
  const auto& o = options_;
  CheckShape(in.images, {kAnyDim, kAnyDim, 3, kAnyDim, kAnyDim}, "images");
  CheckFloating(in.images, "images");
  const int64_t b = in.images.size(0);
  const int64_t v = in.images.size(1);
  const int64_t img_h = in.images.size(3);
  const int64_t img_w = in.images.size(4);
  CheckShape(in.intrinsics, {b, v, 3, 3}, "intrinsics");
  CheckShape(in.extrinsics, {b, v, 4, 4}, "extrinsics");
  CheckShape(in.depth, {b, img_h / kGridStride, img_w / kGridStride}, "depth");
  CheckSameDevice(in.images, in.depth, "depth");
  CheckSameDevice(in.images, in.intrinsics, "intrinsics");
  CheckSameDevice(in.images, in.extrinsics, "extrinsics");
  const bool multi_view = o.photo.enabled || o.ssim.enabled || o.feature.enabled;
  CheckArg(!multi_view || v >= 2, "loss: the photo, SSIM and feature terms need V >= 2 views");

  LossResult r;
  const auto zero = Zero(in.depth);
  r.photo = r.photo_colour = r.photo_gradient = r.ssim = zero;
  r.smooth = r.smooth_first = r.smooth_second = r.feature = r.supervised = zero;
  r.valid_fraction = zero;

  const auto colours = ColourAtGrid(in.images, o.colour_grid).to(in.depth.dtype());
  const auto k_grid = geometry::ScaleIntrinsics(in.intrinsics, 1.0 / kGridStride);  // (B, V, 3, 3)
  const auto ref_colour = colours.select(1, 0);                                     // (B, 3, h, w)
  const int64_t h = in.depth.size(1);
  const int64_t w = in.depth.size(2);

  if (o.feature.enabled) {
    CheckArg(in.features != nullptr, "loss: the feature term is on but no VGG features given");
    for (const auto& layer : o.feature.layers) {
      const int stride = VggLayerStride(layer.index);
      CheckArg(img_h % stride == 0 && img_w % stride == 0,
               "loss: image size must be a multiple of " + std::to_string(stride) +
                   " for VGG layer " + std::to_string(layer.index));
      const auto& f = in.features->Get(layer.index);
      CheckShape(f,
                 {b, v, kAnyDim, img_h / stride, img_w / stride},
                 "VGG features of layer " + std::to_string(layer.index));
      CheckSameDevice(in.images, f, "VGG features of layer " + std::to_string(layer.index));
      r.feature_layers.push_back(layer.index);
      r.feature_per_layer.push_back(zero);
    }
  }
  std::vector<LayerInputs> feature_layers;
  if (o.feature.enabled) {
    const auto t = in.depth.scalar_type();
    for (const auto& layer : o.feature.layers) {
      const int index = layer.index, stride = VggLayerStride(index);
      const auto& maps = in.features->Get(index);
      LayerInputs f;
      if (PixelSamplerSupports(maps) && (t == at::kFloat || t == at::kDouble)) {
        f.views = maps.permute({0, 1, 3, 4, 2}).to(t).contiguous();
      } else {
        f.ref = maps.select(1, 0).to(t);
      }
      // Each layer uses the intrinsics of its own scale; the release's layer-22 bug kept K/4.
      const double scale =
          (o.feature.release_layer22_intrinsics && index == 22) ? 1.0 / kGridStride : 1.0 / stride;
      f.k = geometry::ScaleIntrinsics(in.intrinsics, scale);
      f.depth =
          DepthAtLayer(in.depth, stride, maps.size(3), maps.size(4), o.feature.depth_resampling);
      feature_layers.push_back(std::move(f));
    }
  }

  for (int64_t src = 1; src < v; ++src) {
    const auto src_from_ref =
        SourceFromReference(in.extrinsics.select(1, 0), in.extrinsics.select(1, src));
    if (o.photo.enabled || o.ssim.enabled) {
      const auto warp = geometry::WarpByDepth(
          in.depth, k_grid.select(1, 0), k_grid.select(1, src), src_from_ref, h, w, o.min_depth);
      const auto warped = SampleWarped(colours.select(1, src), warp);
      const auto valid = ValidOf(warp, warped, o.valid_mask);  // (B, 1 or 3, h, w)
      r.valid_fraction = r.valid_fraction + valid.mean() / static_cast<double>(v - 1);
      if (o.photo.enabled) {
        const auto photo =
            PhotometricLoss(ref_colour, warped, valid, o.photo.penalty, o.valid_mask);
        r.photo_colour = r.photo_colour + photo.colour;
        if (o.photo.gradient_enabled) r.photo_gradient = r.photo_gradient + photo.gradient;
      }
      if (o.ssim.enabled) r.ssim = r.ssim + SsimLoss(ref_colour, warped, valid, o.ssim);
    }
    if (o.feature.enabled) {
      for (size_t l = 0; l < o.feature.layers.size(); ++l) {
        const auto& f = feature_layers[l];
        const auto& maps = in.features->Get(o.feature.layers[l].index);
        const auto warp = geometry::WarpByDepth(f.depth,
                                                f.k.select(1, 0),
                                                f.k.select(1, src),
                                                src_from_ref,
                                                maps.size(3),
                                                maps.size(4),
                                                o.min_depth);
        r.feature_per_layer[l] = r.feature_per_layer[l] +
                                 FeatureTerm(f, maps, src, warp, o.feature.penalty, o.valid_mask);
      }
    }
  }
  if (o.photo.enabled) r.photo = r.photo_colour + o.photo.gradient_weight * r.photo_gradient;
  if (o.smooth.enabled) {
    const auto s =
        SmoothnessLoss(in.depth, ref_colour, o.smooth.alpha_first, o.smooth.alpha_second);
    r.smooth_first = s.first;
    r.smooth_second = s.second;
    r.smooth = o.smooth.first_order_weight * s.first + o.smooth.second_order_weight * s.second;
  }
  for (size_t l = 0; l < r.feature_per_layer.size(); ++l) {
    r.feature = r.feature + o.feature.layers[l].weight * r.feature_per_layer[l];
  }
  if (o.supervised.enabled) {
    CheckArg(in.depth_gt.defined(), "loss: the supervised term is on but no depth_gt given");
    CheckSameDevice(in.depth, in.depth_gt, "depth_gt");
    const auto mask = in.depth_gt_mask.defined() ? in.depth_gt_mask : (in.depth_gt > 0);
    r.supervised =
        SupervisedDepthLoss(in.depth, in.depth_gt.to(in.depth.dtype()), mask, o.supervised.penalty);
  }
  r.pixel = zero;
  if (o.photo.enabled) r.pixel = r.pixel + o.photo.weight * r.photo;
  if (o.ssim.enabled) r.pixel = r.pixel + o.ssim.weight * r.ssim;
  if (o.smooth.enabled) r.pixel = r.pixel + o.smooth.weight * r.smooth;
  r.total = o.gamma_pixel * r.pixel + o.gamma_feature * r.feature;
  if (o.supervised.enabled) r.total = r.total + o.supervised.weight * r.supervised;
  return r;
}

}  // namespace m3vs::loss
