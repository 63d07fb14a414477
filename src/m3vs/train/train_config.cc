#include "m3vs/train/train_config.h"

#include <functional>
#include <sstream>

#include "m3vs/loss/loss_config.h"
#include "m3vs/util/config_values.h"
#include "m3vs/util/errors.h"

namespace m3vs::train {
namespace {

using Setter = std::function<void(TrainConfig*, const std::string& key, const std::string& v)>;

// A view or depth count (int fields of geometry::ViewOptions): out of int's range is refused.
int ParseConfigCount(const std::string& key, const std::string& value) {
  const int64_t n = ParseConfigInt(key, value);
  CheckArg(n >= 0 && n <= 1000000, key + ": expected a count in [0, 1000000], got " + value);
  return static_cast<int>(n);
}

// One row per key: the single place where a key, its field and its parser meet.
const std::map<std::string, Setter>& Setters() {
  static const std::map<std::string, Setter> setters = {
      {"train.mode",
       [](TrainConfig* c, const std::string& k, const std::string& v) {
         const std::string t = TrimSpaces(v);
         if (t == "unsupervised") {
           c->train.mode = TrainMode::kUnsupervised;
         } else if (t == "supervised") {
           c->train.mode = TrainMode::kSupervised;
         } else {
           throw InvalidArgument(k + ": expected unsupervised or supervised, got '" + v + "'");
         }
       }},
      {"train.loss_depth",
       [](TrainConfig* c, const std::string& k, const std::string& v) {
         const std::string t = TrimSpaces(v);
         if (t == "refined") {
           c->train.loss_depth = LossDepth::kRefined;
         } else if (t == "initial") {
           c->train.loss_depth = LossDepth::kInitial;
         } else {
           throw InvalidArgument(k + ": expected refined or initial, got '" + v + "'");
         }
       }},
      {"train.epochs",
       [](TrainConfig* c, auto& k, auto& v) { c->train.epochs = ParseConfigInt(k, v); }},
      {"train.lr",
       [](TrainConfig* c, auto& k, auto& v) { c->train.lr.base_lr = ParseConfigDouble(k, v); }},
      {"train.lr_gamma",
       [](TrainConfig* c, auto& k, auto& v) { c->train.lr.gamma = ParseConfigDouble(k, v); }},
      {"train.lr_milestones",
       [](TrainConfig* c, auto& k, auto& v) {
         c->train.lr.milestones.clear();
         for (const auto& m : SplitConfigList(v)) {
           c->train.lr.milestones.push_back(static_cast<int>(ParseConfigInt(k, m)));
         }
       }},
      {"train.adam_beta1",
       [](TrainConfig* c, auto& k, auto& v) { c->train.adam_beta1 = ParseConfigDouble(k, v); }},
      {"train.adam_beta2",
       [](TrainConfig* c, auto& k, auto& v) { c->train.adam_beta2 = ParseConfigDouble(k, v); }},
      {"train.adam_eps",
       [](TrainConfig* c, auto& k, auto& v) { c->train.adam_eps = ParseConfigDouble(k, v); }},
      {"train.weight_decay",
       [](TrainConfig* c, auto& k, auto& v) { c->train.weight_decay = ParseConfigDouble(k, v); }},
      {"train.seed",
       [](TrainConfig* c, auto& k, auto& v) {
         c->train.seed = static_cast<uint64_t>(ParseConfigInt(k, v));
       }},
      {"train.checkpoint_every",
       [](TrainConfig* c, auto& k, auto& v) { c->train.checkpoint_every = ParseConfigInt(k, v); }},
      {"train.distributed_timeout_s",
       [](TrainConfig* c, auto& k, auto& v) {
         c->train.distributed_timeout_s = ParseConfigInt(k, v);
       }},
      {"train.max_steps",
       [](TrainConfig* c, auto& k, auto& v) { c->train.max_steps = ParseConfigInt(k, v); }},
      {"train.max_consecutive_nonfinite",
       [](TrainConfig* c, auto& k, auto& v) {
         c->train.max_consecutive_nonfinite = ParseConfigInt(k, v);
       }},
      {"train.log_every",
       [](TrainConfig* c, auto& k, auto& v) { c->train.log_every = ParseConfigInt(k, v); }},
      {"train.threads",
       [](TrainConfig* c, auto& k, auto& v) { c->train.threads = ParseConfigInt(k, v); }},
      {"train.out_dir", [](TrainConfig* c, auto&, auto& v) { c->train.out_dir = TrimSpaces(v); }},
      {"train.vgg_weights",
       [](TrainConfig* c, auto&, auto& v) { c->train.vgg_weights = TrimSpaces(v); }},
      {"train.device", [](TrainConfig* c, auto&, auto& v) { c->train.device = TrimSpaces(v); }},
      {"data.root", [](TrainConfig* c, auto&, auto& v) { c->data.root = TrimSpaces(v); }},
      {"data.format",
       [](TrainConfig* c, auto&, auto& v) { c->data.format = ParseDataFormat(TrimSpaces(v)); }},
      {"data.scans",
       [](TrainConfig* c, auto&, auto& v) {
         c->data.scans.clear();
         for (const auto& s : SplitConfigList(v)) {
           if (!TrimSpaces(s).empty()) c->data.scans.push_back(TrimSpaces(s));
         }
       }},
      {"data.scans_weight",
       [](TrainConfig* c, auto& k, auto& v) { c->data.scans_weight = ParseConfigDouble(k, v); }},
      {"data.crop_width",
       [](TrainConfig* c, auto& k, auto& v) { c->data.crop_width = ParseConfigInt(k, v); }},
      {"data.crop_height",
       [](TrainConfig* c, auto& k, auto& v) { c->data.crop_height = ParseConfigInt(k, v); }},
      {"data.crops_per_view",
       [](TrainConfig* c, auto& k, auto& v) { c->data.crops_per_view = ParseConfigInt(k, v); }},
      {"train.max_minutes",
       [](TrainConfig* c, auto& k, auto& v) { c->train.max_minutes = ParseConfigDouble(k, v); }},
      {"train.init_weights",
       [](TrainConfig* c, auto&, auto& v) { c->train.init_weights = TrimSpaces(v); }},
      {"data.train_list",
       [](TrainConfig* c, auto&, auto& v) { c->data.train_list = TrimSpaces(v); }},
      {"data.val_list", [](TrainConfig* c, auto&, auto& v) { c->data.val_list = TrimSpaces(v); }},
      {"data.batch_size",
       [](TrainConfig* c, auto& k, auto& v) { c->data.batch_size = ParseConfigInt(k, v); }},
      {"data.views",
       [](TrainConfig* c, auto& k, auto& v) { c->data.view.num_views = ParseConfigCount(k, v); }},
      {"data.val_views",
       [](TrainConfig* c, auto& k, auto& v) { c->data.val_views = ParseConfigInt(k, v); }},
      {"data.num_depth",
       [](TrainConfig* c, auto& k, auto& v) { c->data.view.num_depth = ParseConfigCount(k, v); }},
      {"data.interval_scale",
       [](TrainConfig* c, auto& k, auto& v) {
         c->data.view.interval_scale = ParseConfigDouble(k, v);
       }},
      {"data.max_width",
       [](TrainConfig* c, auto& k, auto& v) { c->data.max_width = ParseConfigInt(k, v); }},
      {"data.max_height",
       [](TrainConfig* c, auto& k, auto& v) { c->data.max_height = ParseConfigInt(k, v); }},
      {"data.workers",
       [](TrainConfig* c, auto& k, auto& v) { c->data.workers = ParseConfigInt(k, v); }},
      {"data.max_val_samples",
       [](TrainConfig* c, auto& k, auto& v) { c->data.max_val_samples = ParseConfigInt(k, v); }},
      {"data.shuffle",
       [](TrainConfig* c, auto& k, auto& v) { c->data.shuffle = ParseConfigBool(k, v); }},
  };
  return setters;
}

bool StartsWith(const std::string& s, const char* prefix) { return s.rfind(prefix, 0) == 0; }

}  // namespace

void TrainConfig::Check() const {
  train.Check();
  data.Check();
  model.Check();
  loss.Check();
}

std::string TrainConfig::ToString() const {
  std::ostringstream os;
  os << "train: " << train.ToString() << "\n"
     << "data: " << data.ToString() << "\n"
     << "model: " << model.ToString() << "\n"
     << "loss: " << loss.ToString() << "\n";
  return os.str();
}

void ApplyTrainConfig(const std::map<std::string, std::string>& values, TrainConfig* config) {
  std::map<std::string, std::string> loss_values, model_values;
  for (const auto& [key, value] : values) {
    if (StartsWith(key, "loss.")) {
      loss_values[key] = value;
    } else if (StartsWith(key, "model.")) {
      model_values[key] = value;
    } else {
      auto it = Setters().find(key);
      if (it == Setters().end()) {
        throw InvalidArgument("unknown config key '" + key +
                              "' (see docs/training.md for the keys)");
      }
      it->second(config, key, value);
    }
  }
  ApplyModelConfig(model_values, &config->model);
  loss::ApplyLossConfig(loss_values, &config->loss);
  config->Check();
}

void ApplyModelConfig(const std::map<std::string, std::string>& values,
                      model::M3vsNetOptions* options) {
  for (const auto& [key, value] : values) {
    if (key == "model.feature_net") {
      options->feature_net = model::ParseFeatureNetKind(TrimSpaces(value));
    } else if (key == "model.normal_depth") {
      options->normal_depth = ParseConfigBool(key, value);
    } else if (key == "model.alpha1") {
      options->alpha1 = ParseConfigDouble(key, value);
    } else if (key == "model.normal_depth_variant") {
      options->normal_depth_variant = model::ParseNormalDepthVariant(TrimSpaces(value));
    } else if (key == "model.precision") {
      options->precision = model::ParsePrecision(TrimSpaces(value));
    } else {
      throw InvalidArgument("unknown config key '" + key +
                            "' (model keys: model.feature_net, model.normal_depth, model.alpha1, "
                            "model.normal_depth_variant, model.precision)");
    }
  }
  options->Check();
}

std::vector<std::string> TrainConfigKeys() {
  std::vector<std::string> keys;
  for (const auto& kv : Setters()) keys.push_back(kv.first);
  return keys;
}

}  // namespace m3vs::train
