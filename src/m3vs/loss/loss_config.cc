#include "m3vs/loss/loss_config.h"

#include <algorithm>
#include <cctype>
#include <cstdlib>
#include <functional>

#include "m3vs/util/config_values.h"
#include "m3vs/util/errors.h"

namespace m3vs::loss {
namespace {

bool ParseBool(const std::string& key, const std::string& value) {
  const std::string v = TrimSpaces(value);
  if (v == "true" || v == "1") return true;
  if (v == "false" || v == "0") return false;
  throw InvalidArgument(key + ": expected true or false, got '" + value + "'");
}

template <typename E>
E ParseEnum(const std::string& key, const std::string& value, std::initializer_list<E> all) {
  const std::string v = TrimSpaces(value);
  std::string names;
  for (E e : all) {
    if (ToString(e) == v) return e;
    names += (names.empty() ? "" : ", ") + ToString(e);
  }
  throw InvalidArgument(key + ": expected one of " + names + ", got '" + value + "'");
}

// Default beta of a VGG layer when only the layer list is given (paper; 29 has no paper value).
double DefaultBeta(int index) {
  switch (index) {
    case 8:
      return 0.2;
    case 15:
      return 0.8;
    case 22:
    case 29:
      return 0.4;
  }
  return 1.0;
}

using Setter = std::function<void(const std::string& key, const std::string& v, LossOptions* o)>;

const std::map<std::string, Setter>& Setters() {
  static const auto* setters = new std::map<std::string, Setter>{
      {"loss.preset",
       [](const std::string& k, const std::string& v, LossOptions* o) {
         const std::string p = TrimSpaces(v);
         if (p == "paper") {
           *o = LossOptions();
         } else if (p == "release") {
           *o = LossOptions::Release();
         } else {
           throw InvalidArgument(k + ": expected paper or release, got '" + v + "'");
         }
       }},
      {"loss.gamma_pixel",
       [](auto& k, auto& v, auto* o) { o->gamma_pixel = ParseConfigDouble(k, v); }},
      {"loss.gamma_feature",
       [](auto& k, auto& v, auto* o) { o->gamma_feature = ParseConfigDouble(k, v); }},
      {"loss.photo.enabled", [](auto& k, auto& v, auto* o) { o->photo.enabled = ParseBool(k, v); }},
      {"loss.photo.weight",
       [](auto& k, auto& v, auto* o) { o->photo.weight = ParseConfigDouble(k, v); }},
      {"loss.photo.penalty",
       [](auto& k, auto& v, auto* o) {
         o->photo.penalty = ParseEnum(k, v, {Penalty::kL1, Penalty::kSmoothL1});
       }},
      {"loss.photo.gradient.enabled",
       [](auto& k, auto& v, auto* o) { o->photo.gradient_enabled = ParseBool(k, v); }},
      {"loss.photo.gradient.weight",
       [](auto& k, auto& v, auto* o) { o->photo.gradient_weight = ParseConfigDouble(k, v); }},
      {"loss.ssim.enabled", [](auto& k, auto& v, auto* o) { o->ssim.enabled = ParseBool(k, v); }},
      {"loss.ssim.weight",
       [](auto& k, auto& v, auto* o) { o->ssim.weight = ParseConfigDouble(k, v); }},
      {"loss.ssim.mode",
       [](auto& k, auto& v, auto* o) {
         o->ssim.mode = ParseEnum(k, v, {SsimMode::kWindowed, SsimMode::kReleaseStrip});
       }},
      {"loss.ssim.window",
       [](auto& k, auto& v, auto* o) {
         o->ssim.window = ParseEnum(k, v, {SsimWindow::kGaussian11, SsimWindow::kBox3});
       }},
      {"loss.ssim.c1", [](auto& k, auto& v, auto* o) { o->ssim.c1 = ParseConfigDouble(k, v); }},
      {"loss.ssim.c2", [](auto& k, auto& v, auto* o) { o->ssim.c2 = ParseConfigDouble(k, v); }},
      {"loss.smooth.enabled",
       [](auto& k, auto& v, auto* o) { o->smooth.enabled = ParseBool(k, v); }},
      {"loss.smooth.weight",
       [](auto& k, auto& v, auto* o) { o->smooth.weight = ParseConfigDouble(k, v); }},
      {"loss.smooth.alpha_first",
       [](auto& k, auto& v, auto* o) { o->smooth.alpha_first = ParseConfigDouble(k, v); }},
      {"loss.smooth.alpha_second",
       [](auto& k, auto& v, auto* o) { o->smooth.alpha_second = ParseConfigDouble(k, v); }},
      {"loss.smooth.first_order_weight",
       [](auto& k, auto& v, auto* o) { o->smooth.first_order_weight = ParseConfigDouble(k, v); }},
      {"loss.smooth.second_order_weight",
       [](auto& k, auto& v, auto* o) { o->smooth.second_order_weight = ParseConfigDouble(k, v); }},
      {"loss.feature.enabled",
       [](auto& k, auto& v, auto* o) { o->feature.enabled = ParseBool(k, v); }},
      {"loss.feature.layers",
       [](auto& k, auto& v, auto* o) {
         std::vector<FeatureLayer> layers;
         for (const auto& item : SplitConfigList(v)) {
           const double d = ParseConfigDouble(k, item);
           const int index = static_cast<int>(d);
           CheckArg(index == d, k + ": layer indices must be integers, got '" + item + "'");
           layers.push_back({index, DefaultBeta(index)});
         }
         o->feature.layers = layers;
       }},
      {"loss.feature.weights",
       [](auto& k, auto& v, auto* o) {
         const auto items = SplitConfigList(v);
         CheckArg(items.size() == o->feature.layers.size(),
                  k + ": " + std::to_string(items.size()) + " weights for " +
                      std::to_string(o->feature.layers.size()) + " layers");
         for (size_t i = 0; i < items.size(); ++i) {
           o->feature.layers[i].weight = ParseConfigDouble(k, items[i]);
         }
       }},
      {"loss.feature.penalty",
       [](auto& k, auto& v, auto* o) {
         o->feature.penalty = ParseEnum(k, v, {Penalty::kL1, Penalty::kSmoothL1});
       }},
      {"loss.feature.depth_resampling",
       [](auto& k, auto& v, auto* o) {
         o->feature.depth_resampling =
             ParseEnum(k, v, {DepthResampling::kAligned, DepthResampling::kRelease});
       }},
      {"loss.feature.release_layer22_intrinsics",
       [](auto& k, auto& v, auto* o) { o->feature.release_layer22_intrinsics = ParseBool(k, v); }},
      {"loss.supervised.enabled",
       [](auto& k, auto& v, auto* o) { o->supervised.enabled = ParseBool(k, v); }},
      {"loss.supervised.weight",
       [](auto& k, auto& v, auto* o) { o->supervised.weight = ParseConfigDouble(k, v); }},
      {"loss.supervised.penalty",
       [](auto& k, auto& v, auto* o) {
         o->supervised.penalty = ParseEnum(k, v, {Penalty::kL1, Penalty::kSmoothL1});
       }},
      {"loss.colour_grid",
       [](auto& k, auto& v, auto* o) {
         o->colour_grid = ParseEnum(k, v, {ColourGrid::kOffset0, ColourGrid::kReleaseOffset1});
       }},
      {"loss.valid_mask",
       [](auto& k, auto& v, auto* o) {
         o->valid_mask = ParseEnum(k, v, {ValidMask::kGeometric, ValidMask::kRelease});
       }},
      {"loss.min_depth", [](auto& k, auto& v, auto* o) { o->min_depth = ParseConfigDouble(k, v); }},
  };
  return *setters;
}

}  // namespace

void SetLossOption(const std::string& key, const std::string& value, LossOptions* options) {
  const auto& setters = Setters();
  const auto it = setters.find(key);
  if (it == setters.end()) {
    throw InvalidArgument("unknown loss config key '" + key + "' (docs/loss.md lists the keys)");
  }
  it->second(key, value, options);
}

void ApplyLossConfig(const std::map<std::string, std::string>& config, LossOptions* options) {
  const auto preset = config.find("loss.preset");
  if (preset != config.end()) SetLossOption(preset->first, preset->second, options);
  for (const auto& [key, value] : config) {
    if (key.rfind("loss.", 0) != 0 || key == "loss.preset") continue;
    SetLossOption(key, value, options);
  }
  options->Check();
}

std::vector<std::string> LossConfigKeys() {
  std::vector<std::string> keys;
  for (const auto& [key, setter] : Setters()) keys.push_back(key);
  return keys;
}

}  // namespace m3vs::loss
