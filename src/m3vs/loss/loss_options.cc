#include "m3vs/loss/loss_options.h"

#include <algorithm>
#include <cmath>
#include <set>
#include <sstream>

#include "m3vs/util/errors.h"

namespace m3vs::loss {
namespace {

bool IsFiniteNonNegative(double v) { return std::isfinite(v) && v >= 0.0; }

const char* Bool(bool b) { return b ? "true" : "false"; }

}  // namespace

std::string ToString(Penalty p) {
  switch (p) {
    case Penalty::kL1:
      return "l1";
    case Penalty::kSmoothL1:
      return "smooth_l1";
  }
  return "?";
}

std::string ToString(ValidMask m) { return m == ValidMask::kGeometric ? "geometric" : "release"; }

std::string ToString(ColourGrid g) {
  switch (g) {
    case ColourGrid::kOffset0:
      return "offset0";
    case ColourGrid::kReleaseOffset1:
      return "release_offset1";
  }
  return "?";
}

std::string ToString(DepthResampling r) {
  switch (r) {
    case DepthResampling::kAligned:
      return "aligned";
    case DepthResampling::kRelease:
      return "release";
  }
  return "?";
}

std::string ToString(SsimMode m) {
  switch (m) {
    case SsimMode::kWindowed:
      return "windowed";
    case SsimMode::kReleaseStrip:
      return "release_strip";
  }
  return "?";
}

std::string ToString(SsimWindow w) {
  switch (w) {
    case SsimWindow::kGaussian11:
      return "gaussian11";
    case SsimWindow::kBox3:
      return "box3";
  }
  return "?";
}

LossOptions LossOptions::Release() {
  LossOptions o;
  o.photo.penalty = Penalty::kSmoothL1;
  o.ssim.mode = SsimMode::kReleaseStrip;
  o.smooth.weight = 0.0067;
  o.smooth.alpha_first = 1.0;
  o.smooth.alpha_second = 1.0;
  o.feature.penalty = Penalty::kSmoothL1;
  o.feature.depth_resampling = DepthResampling::kRelease;
  o.feature.release_layer22_intrinsics = true;
  o.colour_grid = ColourGrid::kReleaseOffset1;
  o.valid_mask = ValidMask::kRelease;
  o.min_depth = 0.0;
  return o;
}

std::vector<int> LossOptions::RequiredVggLayers() const {
  std::set<int> layers;
  if (feature.enabled) {
    for (const auto& l : feature.layers) layers.insert(l.index);
  }
  return {layers.begin(), layers.end()};
}

void LossOptions::Check() const {
  CheckArg(IsFiniteNonNegative(gamma_pixel), "loss: gamma_pixel must be finite and >= 0");
  CheckArg(IsFiniteNonNegative(gamma_feature), "loss: gamma_feature must be finite and >= 0");
  CheckArg(IsFiniteNonNegative(photo.weight), "loss.photo.weight must be finite and >= 0");
  CheckArg(IsFiniteNonNegative(photo.gradient_weight),
           "loss.photo.gradient.weight must be finite and >= 0");
  CheckArg(IsFiniteNonNegative(ssim.weight), "loss.ssim.weight must be finite and >= 0");
  CheckArg(std::isfinite(ssim.c1) && ssim.c1 > 0, "loss.ssim.c1 must be > 0");
  CheckArg(std::isfinite(ssim.c2) && ssim.c2 > 0, "loss.ssim.c2 must be > 0");
  CheckArg(IsFiniteNonNegative(smooth.weight), "loss.smooth.weight must be finite and >= 0");
  CheckArg(IsFiniteNonNegative(smooth.alpha_first), "loss.smooth.alpha_first must be >= 0");
  CheckArg(IsFiniteNonNegative(smooth.alpha_second), "loss.smooth.alpha_second must be >= 0");
  CheckArg(IsFiniteNonNegative(smooth.first_order_weight),
           "loss.smooth.first_order_weight must be >= 0");
  CheckArg(IsFiniteNonNegative(smooth.second_order_weight),
           "loss.smooth.second_order_weight must be >= 0");
  CheckArg(IsFiniteNonNegative(supervised.weight), "loss.supervised.weight must be >= 0");
  CheckArg(std::isfinite(min_depth) && min_depth >= 0, "loss.min_depth must be >= 0");
  if (feature.enabled) {
    CheckArg(!feature.layers.empty(), "loss.feature.layers: empty while the feature term is on");
  }
  std::set<int> seen;
  for (const auto& l : feature.layers) {
    CheckArg(l.index == 8 || l.index == 15 || l.index == 22 || l.index == 29,
             "loss.feature.layers: VGG16 layer " + std::to_string(l.index) +
                 " is not one of 8, 15, 22, 29");
    CheckArg(seen.insert(l.index).second,
             "loss.feature.layers: layer " + std::to_string(l.index) + " listed twice");
    CheckArg(IsFiniteNonNegative(l.weight), "loss.feature.weights must be finite and >= 0");
  }
  const bool any =
      photo.enabled || ssim.enabled || smooth.enabled || feature.enabled || supervised.enabled;
  CheckArg(any, "loss: every term is disabled");
}

std::string LossOptions::ToString() const {
  std::ostringstream os;
  os << "LossOptions(gamma_pixel=" << gamma_pixel << ", gamma_feature=" << gamma_feature
     << ", photo={enabled=" << Bool(photo.enabled) << ", weight=" << photo.weight
     << ", penalty=" << loss::ToString(photo.penalty)
     << ", gradient_enabled=" << Bool(photo.gradient_enabled)
     << ", gradient_weight=" << photo.gradient_weight << "}, ssim={enabled=" << Bool(ssim.enabled)
     << ", weight=" << ssim.weight << ", mode=" << loss::ToString(ssim.mode)
     << ", window=" << loss::ToString(ssim.window) << ", c1=" << ssim.c1 << ", c2=" << ssim.c2
     << "}, smooth={enabled=" << Bool(smooth.enabled) << ", weight=" << smooth.weight
     << ", alpha_first=" << smooth.alpha_first << ", alpha_second=" << smooth.alpha_second
     << ", first_order_weight=" << smooth.first_order_weight
     << ", second_order_weight=" << smooth.second_order_weight
     << "}, feature={enabled=" << Bool(feature.enabled) << ", layers=[";
  for (size_t i = 0; i < feature.layers.size(); ++i) {
    os << (i ? ", " : "") << feature.layers[i].index << ":" << feature.layers[i].weight;
  }
  os << "], penalty=" << loss::ToString(feature.penalty)
     << ", depth_resampling=" << loss::ToString(feature.depth_resampling)
     << ", release_layer22_intrinsics=" << Bool(feature.release_layer22_intrinsics)
     << "}, supervised={enabled=" << Bool(supervised.enabled) << ", weight=" << supervised.weight
     << ", penalty=" << loss::ToString(supervised.penalty)
     << "}, colour_grid=" << loss::ToString(colour_grid)
     << ", valid_mask=" << loss::ToString(valid_mask) << ", min_depth=" << min_depth << ")";
  return os.str();
}

}  // namespace m3vs::loss
