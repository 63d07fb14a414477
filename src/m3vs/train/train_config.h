// The whole configuration of a training run, filled from flat "section.key" -> text pairs (a
// JSON/YAML/TOML file read by m3vs::io::ReadConfigFile, then --set overrides).
#pragma once

#include <map>
#include <string>
#include <vector>

#include "m3vs/loss/loss_options.h"
#include "m3vs/model/m3vsnet.h"
#include "m3vs/train/train_options.h"

namespace m3vs::train {

struct TrainConfig {
  TrainOptions train;
  DataOptions data;
  // The precision follows the hardware unless the config names one (model/precision.h).
  model::M3vsNetOptions model = [] {
    model::M3vsNetOptions o;
    o.precision = model::Precision::kAuto;
    return o;
  }();
  loss::LossOptions loss;

  void Check() const;
  // Every value as "key=value" lines, sorted: stored in checkpoints and logs.
  std::string ToString() const;
};

// Applies every pair; keys must start with train., data., model. or loss. and be known
// (InvalidArgument names an unknown key). Calls config->Check() at the end.
void ApplyTrainConfig(const std::map<std::string, std::string>& values, TrainConfig* config);

// Applies the "model.*" keys to the network options: model.feature_net (paper|release|plain;
// pyramid = release), model.normal_depth (bool), model.alpha1. Unknown keys throw.
void ApplyModelConfig(const std::map<std::string, std::string>& values,
                      model::M3vsNetOptions* options);

// The accepted train.* and data.* keys, sorted (model.* and loss.* are documented by their
// modules).
std::vector<std::string> TrainConfigKeys();

}  // namespace m3vs::train
