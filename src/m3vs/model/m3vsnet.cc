#include "m3vs/model/m3vsnet.h"

#include <ATen/ATen.h>

#include <algorithm>
#include <array>
#include <sstream>
#include <utility>

#include "m3vs/geometry/camera.h"
#include "m3vs/model/cost_volume.h"
#include "m3vs/model/normal_depth.h"
#include "m3vs/util/errors.h"
#include "m3vs/util/tensor_checks.h"

namespace m3vs::model {

void M3vsNetOptions::Check() const {
  CheckArg(alpha1 >= 0, "M3vsNetOptions.alpha1 must be >= 0");
  CheckArg(depth_chunk >= 0, "M3vsNetOptions.depth_chunk must be >= 0");
  CheckArg(tile_size >= 0 && tile_size % 8 == 0,
           "M3vsNetOptions.tile_size must be 0 or a positive multiple of 8");
  CheckArg(tile_margin % 8 == 0 && tile_margin >= CostRegNetImpl::kReceptiveRadius,
           "M3vsNetOptions.tile_margin must be a multiple of 8 and >= " +
               std::to_string(CostRegNetImpl::kReceptiveRadius));
}

namespace {

// The shortest decimal form that reads back as the same double ("0.1", not "0.10000000000000001").
std::string ShortestDouble(double x) {
  for (int digits = 6; digits < 17; ++digits) {
    std::ostringstream os;
    os.precision(digits);
    os << x;
    if (std::stod(os.str()) == x) return os.str();
  }
  std::ostringstream os;
  os.precision(17);
  os << x;
  return os.str();
}

}  // namespace

std::string M3vsNetOptions::ToString() const {
  std::ostringstream os;
  os << "feature_net=" << model::ToString(feature_net) << " normal_depth=" << normal_depth
     << " alpha1=" << ShortestDouble(alpha1)
     << " normal_depth_variant=" << model::ToString(normal_depth_variant)
     << " return_prob_volume=" << return_prob_volume << " precision=" << model::ToString(precision)
     << " depth_chunk=" << depth_chunk << " tile_size=" << tile_size
     << " tile_margin=" << tile_margin;
  return os.str();
}

M3vsNetOptions M3vsNetOptions::Parse(const std::string& text) {
  M3vsNetOptions o;
  std::istringstream is(text);
  std::string item;
  auto to_bool = [](const std::string& key, const std::string& v) {
    CheckArg(v == "0" || v == "1", "M3vsNetOptions: " + key + " must be 0 or 1, got " + v);
    return v == "1";
  };
  auto to_int = [](const std::string& key, const std::string& v) -> int64_t {
    try {
      size_t used = 0;
      const long long x = std::stoll(v, &used);
      if (used == v.size()) return x;
    } catch (const std::exception&) {
    }
    throw InvalidArgument("M3vsNetOptions: " + key + " must be an integer, got '" + v + "'");
  };
  while (is >> item) {
    const auto eq = item.find('=');
    CheckArg(eq != std::string::npos, "M3vsNetOptions: expected key=value, got '" + item + "'");
    const std::string key = item.substr(0, eq), value = item.substr(eq + 1);
    if (key == "feature_net") {
      o.feature_net = ParseFeatureNetKind(value);
    } else if (key == "normal_depth") {
      o.normal_depth = to_bool(key, value);
    } else if (key == "alpha1") {
      try {
        o.alpha1 = std::stod(value);
      } catch (const std::exception&) {
        throw InvalidArgument("M3vsNetOptions: alpha1 must be a number, got '" + value + "'");
      }
    } else if (key == "normal_depth_variant") {
      o.normal_depth_variant = ParseNormalDepthVariant(value);
    } else if (key == "return_prob_volume") {
      o.return_prob_volume = to_bool(key, value);
    } else if (key == "precision") {
      o.precision = ParsePrecision(value);
    } else if (key == "depth_chunk") {
      o.depth_chunk = to_int(key, value);
    } else if (key == "tile_size") {
      o.tile_size = to_int(key, value);
    } else if (key == "tile_margin") {
      o.tile_margin = to_int(key, value);
    } else {
      throw InvalidArgument("M3vsNetOptions: unknown key '" + key + "'");
    }
  }
  o.Check();
  return o;
}

M3vsNetImpl::M3vsNetImpl(const M3vsNetOptions& options) : options_(options) {
  options_.Check();
  options_.precision = ResolvePrecision(options_.precision, c10::DeviceType::CPU);
  switch (options_.feature_net) {
    case FeatureNetKind::kRelease:
      release_ = register_module("feature", PyramidFeatureNet());
      break;
    case FeatureNetKind::kPlain:
      plain_ = register_module("feature", PlainFeatureNet());
      break;
    case FeatureNetKind::kPaper:
      paper_ = register_module("feature", PaperFeatureNet());
      break;
  }
  cost_regularization = register_module("cost_regularization", CostRegNet());
}

void M3vsNetImpl::SetOptions(const M3vsNetOptions& options) {
  options.Check();
  CheckArg(options.feature_net == options_.feature_net,
           "M3vsNet::SetOptions: feature_net cannot change after construction");
  options_ = options;
  // kAuto follows where the weights are now (a model already moved to CUDA gets bf16).
  const auto params = parameters();
  const auto device = params.empty() ? c10::DeviceType::CPU : params.front().device().type();
  options_.precision = ResolvePrecision(options_.precision, device);
}

at::Tensor M3vsNetImpl::ExtractFeatures(const at::Tensor& image, int64_t views) {
  if (release_) return release_(image, views);
  if (paper_) return paper_(image, views);
  return plain_(image, views);
}

CostVolumeBuilder M3vsNetImpl::MakeCostVolumeBuilder(const c10::Device& device) const {
  // bf16 features where the fused kernel takes them (it accumulates in float): the ATen path
  // would accumulate E[x^2] - E[x]^2 in bf16 and cancel catastrophically.
  const bool bf16 = options_.precision == Precision::kBFloat16;
  return CostVolumeBuilder(CostVolumeKernel::kAuto, device, bf16 ? at::kBFloat16 : at::kFloat);
}

at::Tensor M3vsNetImpl::ViewFeatures(const at::Tensor& images) {
  return ViewFeatures(images, MakeCostVolumeBuilder(images.device()));
}

at::Tensor M3vsNetImpl::ViewFeatures(const at::Tensor& images, const CostVolumeBuilder& builder) {
  const bool bf16 = options_.precision == Precision::kBFloat16;
  const int64_t b = images.size(0), v = images.size(1);
  // All views in one batch (view-major), BatchNorm statistics per view in training as the
  // release's one-view-at-a-time loop. One call instead of V: ATen sends a CPU convolution with
  // a batch of 1 and few values (the 1/8 and 1/16 levels of small images) to its slow reference
  // kernel, forward and backward, at a tenth of oneDNN's speed.
  auto stacked = images.transpose(0, 1).reshape({v * b, 3, images.size(3), images.size(4)});
  // The feature net stays float32 even in bf16: 15 bf16 layers moved 3-7% of the depths by
  // more than half an interval (tests/precision_test.cc); rounding only its output does not.
  auto flat = ExtractFeatures(stacked, v).to(bf16 ? at::kBFloat16 : at::kFloat);
  auto features = flat.view({v, b, flat.size(1), flat.size(2), flat.size(3)})
                      .transpose(0, 1)
                      .contiguous();  // (B, V, 32, H/4, W/4)
  // bf16 features go straight into the fused kernel (float accumulation, bf16 volume out).
  if (bf16 && !builder.fused()) features = features.to(at::kFloat);
  return features;
}

at::Tensor M3vsNetImpl::CostVolume(const at::Tensor& features,
                                   const at::Tensor& intrinsics_quarter,
                                   const at::Tensor& extrinsics,
                                   const at::Tensor& depth_values,
                                   const geometry::PixelWindow& window,
                                   const CostVolumeBuilder& builder,
                                   const at::Tensor& out) {
  StageScope scope(observer_, Stage::kCostVolume);
  const int64_t chunk = Inference(*this) ? options_.depth_chunk : 0;
  auto volume =
      builder.Build(features, intrinsics_quarter, extrinsics, depth_values, window, chunk, out);
  if (out.defined()) return volume;
  return volume.to(UNetDtype(options_.precision));
}

at::Tensor M3vsNetImpl::Regularize(const at::Tensor& features,
                                   const at::Tensor& intrinsics_quarter,
                                   const at::Tensor& extrinsics,
                                   const at::Tensor& depth_values,
                                   const geometry::PixelWindow& window,
                                   const CostVolumeBuilder& builder) {
  // Planes [d0, d0 + n) of the volume; into `out` when defined.
  auto planes = [&](int64_t d0, int64_t n, const at::Tensor& out) {
    return CostVolume(features,
                      intrinsics_quarter,
                      extrinsics,
                      depth_values.narrow(1, d0, n),
                      window,
                      builder,
                      out);
  };
  const int64_t d = depth_values.size(1), slab = options_.depth_chunk;
  if (Inference(*this) && slab > 0 && slab < d) {
    // The whole volume is never held: conv0 consumes it slab by slab, each plane built once
    // straight into the slab buffer.
    const auto win = window.Resolve(features.size(3), features.size(4));
    const std::array<int64_t, 5> sizes{
        features.size(0), features.size(2), d, win.height, win.width};
    const auto volume_options = features.options().dtype(UNetDtype(options_.precision));
    return cost_regularization
        ->ForwardInSlabs([&](int64_t d0, const at::Tensor& out) { planes(d0, out.size(2), out); },
                         sizes,
                         volume_options,
                         slab)
        .to(at::kFloat);
  }
  return cost_regularization(planes(0, d, {})).to(at::kFloat);  // (B, D, h, w)
}

at::Tensor M3vsNetImpl::RegularizedLogits(const at::Tensor& features,
                                          const at::Tensor& intrinsics_quarter,
                                          const at::Tensor& extrinsics,
                                          const at::Tensor& depth_values) {
  CostVolumeBuilder builder(CostVolumeKernel::kAuto, features.device(), features.scalar_type());
  return RegularizedLogits(features, intrinsics_quarter, extrinsics, depth_values, builder);
}

at::Tensor M3vsNetImpl::RegularizedLogits(const at::Tensor& features,
                                          const at::Tensor& intrinsics_quarter,
                                          const at::Tensor& extrinsics,
                                          const at::Tensor& depth_values,
                                          CostVolumeBuilder& builder) {
  StageScope scope(observer_, Stage::kRegularization);
  const bool inference = Inference(*this);
  const int64_t hf = features.size(3), wf = features.size(4);
  const int64_t tile = options_.tile_size, margin = options_.tile_margin;
  // Every slab and tile of the volume reads the same features: lay them out once.
  if (inference) builder.Prepare(features);
  if (!inference || tile == 0 || (tile >= hf && tile >= wf)) {
    return Regularize(features, intrinsics_quarter, extrinsics, depth_values, {}, builder);
  }
  // Tiles start on multiples of 8 and have sizes that are multiples of 8, so the U-Net's
  // stride-2 grids coincide with the untiled ones; the margin covers the receptive field.
  auto logits = at::empty({features.size(0), depth_values.size(1), hf, wf},
                          features.options().dtype(at::kFloat));
  for (int64_t y = 0; y < hf; y += tile) {
    for (int64_t x = 0; x < wf; x += tile) {
      const int64_t th = std::min(tile, hf - y), tw = std::min(tile, wf - x);
      const int64_t y0 = std::max<int64_t>(0, y - margin), x0 = std::max<int64_t>(0, x - margin);
      const int64_t y1 = std::min(hf, y + th + margin), x1 = std::min(wf, x + tw + margin);
      auto part = Regularize(features,
                             intrinsics_quarter,
                             extrinsics,
                             depth_values,
                             {x0, y0, x1 - x0, y1 - y0},
                             builder);
      logits.narrow(2, y, th).narrow(3, x, tw).copy_(
          part.narrow(2, y - y0, th).narrow(3, x - x0, tw));
    }
  }
  return logits;
}

M3vsNetOutput M3vsNetImpl::forward(const geometry::ViewBatch& batch) {
  const at::Tensor &images = batch.images, &intrinsics = batch.intrinsics,
                   &extrinsics = batch.extrinsics, &depth_values = batch.depth_values;
  CheckShape(images, {kAnyDim, kAnyDim, 3, kAnyDim, kAnyDim}, "images");
  CheckFloating(images, "images");
  const int64_t b = images.size(0), v = images.size(1), h = images.size(3), w = images.size(4);
  CheckArg(v >= 2,
           "M3vsNet: need at least 2 views (reference + sources), got " + std::to_string(v));
  CheckArg(h % 32 == 0 && w % 32 == 0 && h > 0 && w > 0,
           "M3vsNet: image height and width must be multiples of 32, got " + std::to_string(w) +
               "x" + std::to_string(h) + " (crop or resize, e.g. 1600x1200 -> 1600x1184)");
  CheckShape(intrinsics, {b, v, 3, 3}, "intrinsics");
  CheckShape(extrinsics, {b, v, 4, 4}, "extrinsics");
  CheckShape(depth_values, {b, kAnyDim}, "depth_values");
  CheckArg(depth_values.size(1) % 8 == 0 && depth_values.size(1) > 0,
           "M3vsNet: the number of depth hypotheses must be a positive multiple of 8, got " +
               std::to_string(depth_values.size(1)));
  CheckSameDevice(images, intrinsics, "intrinsics");
  CheckSameDevice(images, extrinsics, "extrinsics");
  CheckSameDevice(images, depth_values, "depth_values");
  CheckArg(options_.precision != Precision::kFloat16 || images.is_cuda(),
           "M3vsNet: fp16 precision needs a CUDA device (ATen has no float16 3-D convolution on "
           "the CPU); use bf16 there");

  auto k = intrinsics.to(at::kFloat), e = extrinsics.to(at::kFloat);
  auto dv = depth_values.to(at::kFloat);
  auto k4 = geometry::ScaleIntrinsics(k, 0.25);  // (B, V, 3, 3) for the 1/4 grid
  CostVolumeBuilder builder = MakeCostVolumeBuilder(images.device());
  at::Tensor features;
  {
    StageScope scope(observer_, Stage::kFeatures);
    features = ViewFeatures(images, builder);  // (B, V, 32, H/4, W/4)
  }
  auto logits = RegularizedLogits(features, k4, e, dv, builder);  // (B, D, H/4, W/4)
  features = at::Tensor();
  builder = MakeCostVolumeBuilder(images.device());  // drops the prepared features
  M3vsNetOutput out;
  {
    StageScope scope(observer_, Stage::kHead);
    auto prob = at::softmax(logits, 1);
    logits = at::Tensor();
    out.depth = SoftArgminDepth(prob, dv);
    out.confidence = PhotometricConfidence(prob);
    if (options_.return_prob_volume) out.prob_volume = prob;
  }
  if (options_.normal_depth) {
    StageScope scope(observer_, Stage::kNormalDepth);
    auto k_ref = k4.select(1, 0);
    if (options_.normal_depth_variant == NormalDepthVariant::kRelease) {
      out.normals = DepthToNormalsRelease(out.depth, k_ref);
      out.refined_depth = NormalsToDepthRelease(out.depth, out.normals, k_ref);
    } else {
      out.normals = DepthToNormals(out.depth, k_ref);
      // Colours at 1/4 resolution as in the release's loss: pixels 1, 5, 9... (offset 1).
      auto ref_color = images.select(1, 0).slice(2, 1, h, 4).slice(3, 1, w, 4).to(at::kFloat);
      out.refined_depth = NormalsToDepth(out.depth, out.normals, k_ref, ref_color, options_.alpha1);
    }
  }
  return out;
}

int64_t CountParameters(const torch::nn::Module& module) {
  int64_t n = 0;
  for (const auto& p : module.parameters()) n += p.numel();
  return n;
}

}  // namespace m3vs::model
