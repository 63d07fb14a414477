#include "m3vs/train/train_options.h"

#include <sstream>

#include "m3vs/util/errors.h"

namespace m3vs::train {

std::string ToString(LossDepth d) { return d == LossDepth::kRefined ? "refined" : "initial"; }

std::string ToString(TrainMode m) {
  return m == TrainMode::kUnsupervised ? "unsupervised" : "supervised";
}

void TrainOptions::Check() const {
  lr.Check();
  CheckArg(epochs > 0, "train.epochs must be positive");
  CheckArg(adam_beta1 >= 0 && adam_beta1 < 1 && adam_beta2 >= 0 && adam_beta2 < 1,
           "train.adam_beta1/adam_beta2 must be in [0, 1)");
  CheckArg(adam_eps > 0, "train.adam_eps must be positive");
  CheckArg(weight_decay >= 0, "train.weight_decay must be non-negative");
  CheckArg(checkpoint_every >= 0, "train.checkpoint_every must be non-negative");
  CheckArg(max_steps >= 0, "train.max_steps must be non-negative");
  CheckArg(max_minutes >= 0, "train.max_minutes must be non-negative");
  CheckArg(max_consecutive_nonfinite > 0, "train.max_consecutive_nonfinite must be positive");
  CheckArg(log_every > 0, "train.log_every must be positive");
  CheckArg(distributed_timeout_s > 0, "train.distributed_timeout_s must be positive");
  CheckArg(!out_dir.empty(), "train.out_dir must be set");
  CheckArg(device == "cpu" || device.rfind("cuda", 0) == 0, "train.device must be cpu or cuda[:N]");
}

std::string TrainOptions::ToString() const {
  std::ostringstream os;
  os << "mode=" << train::ToString(mode) << " epochs=" << epochs << " " << lr.ToString() << " adam("
     << adam_beta1 << "," << adam_beta2 << "," << adam_eps << ") wd=" << weight_decay
     << " loss_depth=" << train::ToString(loss_depth) << " seed=" << seed << " device=" << device
     << " out=" << out_dir << " vgg=" << (vgg_weights.empty() ? "random" : vgg_weights);
  if (!init_weights.empty()) os << " init=" << init_weights;
  if (max_steps > 0) os << " max_steps=" << max_steps;
  if (max_minutes > 0) os << " max_minutes=" << max_minutes;
  if (distributed_timeout_s != 120) os << " distributed_timeout_s=" << distributed_timeout_s;
  return os.str();
}

DataFormat ParseDataFormat(const std::string& name) {
  if (name == "auto") return DataFormat::kAuto;
  if (name == "dtu") return DataFormat::kDtu;
  if (name == "scans") return DataFormat::kScans;
  if (name == "blendedmvs") return DataFormat::kBlendedMvs;
  throw InvalidArgument("unknown data.format '" + name + "' (auto, dtu, scans or blendedmvs)");
}

std::string ToString(DataFormat f) {
  switch (f) {
    case DataFormat::kAuto:
      return "auto";
    case DataFormat::kDtu:
      return "dtu";
    case DataFormat::kScans:
      return "scans";
    case DataFormat::kBlendedMvs:
      return "blendedmvs";
  }
  return "unknown";
}

void DataOptions::Check() const {
  CheckArg(!root.empty() || !scans.empty(),
           "data.root or data.scans must be set (a DTU training layout, or scan folders)");
  CheckArg(scans_weight > 0 && scans_weight < 1, "data.scans_weight must lie in (0, 1)");
  CheckArg(crop_width >= 0 && crop_height >= 0 && crops_per_view >= 1,
           "data.crop_width/crop_height must be >= 0 and data.crops_per_view >= 1");
  CheckArg(batch_size > 0, "data.batch_size must be positive");
  CheckArg(view.num_views >= 2 && val_views >= 2,
           "data.views must be at least 2 (reference + source)");
  CheckArg(view.num_depth >= 8 && view.num_depth % 8 == 0,
           "data.num_depth must be a positive multiple of 8 (the 3D U-Net halves it 3 times)");
  CheckArg(view.interval_scale > 0, "data.interval_scale must be positive");
  CheckArg(max_width >= 0 && max_height >= 0, "data.max_width/max_height must be >= 0");
  CheckArg(workers >= 0, "data.workers must be >= 0");
}

std::string DataOptions::ToString() const {
  std::ostringstream os;
  os << "root=" << root << " train=" << train_list << " val=" << val_list << " B=" << batch_size
     << " " << view.ToString() << " val_views=" << val_views;
  if (max_width > 0 || max_height > 0) os << " max=" << max_width << "x" << max_height;
  if (format != DataFormat::kAuto) os << " format=" << train::ToString(format);
  if (!scans.empty()) {
    os << " scans=";
    for (size_t i = 0; i < scans.size(); ++i) os << (i ? "," : "") << scans[i];
    if (!root.empty()) os << " scans_weight=" << scans_weight;
  }
  if (crop_width > 0 || crop_height > 0) {
    os << " crop=" << crop_width << "x" << crop_height << "x" << crops_per_view;
  }
  return os.str();
}

}  // namespace m3vs::train
