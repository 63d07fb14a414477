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
  CheckArg(max_consecutive_nonfinite > 0, "train.max_consecutive_nonfinite must be positive");
  CheckArg(log_every > 0, "train.log_every must be positive");
  CheckArg(!out_dir.empty(), "train.out_dir must be set");
  CheckArg(device == "cpu" || device.rfind("cuda", 0) == 0, "train.device must be cpu or cuda[:N]");
}

std::string TrainOptions::ToString() const {
  std::ostringstream os;
  os << "mode=" << train::ToString(mode) << " epochs=" << epochs << " " << lr.ToString()
     << " adam(" << adam_beta1 << "," << adam_beta2 << "," << adam_eps << ") wd=" << weight_decay
     << " loss_depth=" << train::ToString(loss_depth) << " seed=" << seed << " device=" << device
     << " out=" << out_dir << " vgg=" << (vgg_weights.empty() ? "random" : vgg_weights);
  return os.str();
}

void DataOptions::Check() const {
  CheckArg(!root.empty(), "data.root must be set (a DTU training layout folder)");
  CheckArg(batch_size > 0, "data.batch_size must be positive");
  CheckArg(views >= 2 && val_views >= 2, "data.views must be at least 2 (reference + source)");
  CheckArg(num_depth >= 8 && num_depth % 8 == 0,
           "data.num_depth must be a positive multiple of 8 (the 3D U-Net halves it 3 times)");
  CheckArg(interval_scale > 0, "data.interval_scale must be positive");
  CheckArg(max_width >= 0 && max_height >= 0, "data.max_width/max_height must be >= 0");
  CheckArg(workers >= 0, "data.workers must be >= 0");
}

std::string DataOptions::ToString() const {
  std::ostringstream os;
  os << "root=" << root << " train=" << train_list << " val=" << val_list << " B=" << batch_size
     << " V=" << views << " D=" << num_depth << " interval_scale=" << interval_scale;
  return os.str();
}

}  // namespace m3vs::train
