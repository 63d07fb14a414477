// Training checkpoints: model, optimiser, schedule position, RNG state and the config, in one
// torch::serialize archive written atomically (temporary file, then rename). For inference,
// model::LoadAnyModel (model/model_file.h) reads the model out of such a file.
#pragma once

#include <ATen/core/Tensor.h>
#include <torch/nn/module.h>
#include <torch/optim/optimizer.h>

#include <cstdint>
#include <filesystem>
#include <string>

#include "m3vs/model/m3vsnet.h"

namespace m3vs::train {

// Everything besides the weights that `--resume` needs to continue exactly.
struct TrainState {
  int64_t epoch = 0;              // 0-based epoch the next step belongs to
  int64_t step_in_epoch = 0;      // batches of `epoch` already consumed
  int64_t global_step = 0;        // optimiser steps taken (skipped non-finite steps excluded)
  int64_t nonfinite_skipped = 0;  // steps skipped because the loss was NaN/Inf
  std::string config;             // the full resolved config, "key=value" lines
  std::string model_options;      // model options (ToString()): must match on resume
  std::string vgg_source;         // which VGG16 weights the feature loss used
  std::string data;               // the training data: one "scan: N samples (path)" line each
  at::Tensor rng_state;           // CPU generator state (uint8)
};

// Current CPU RNG state, and restoring it.
at::Tensor CaptureRngState();
void RestoreRngState(const at::Tensor& state);

// Writes model + optimiser + state to `path` atomically.
void SaveCheckpoint(const std::filesystem::path& path,
                    const torch::nn::Module& model,
                    const torch::optim::Optimizer& optimizer,
                    const TrainState& state);

// Reads the state only (cheap check of compatibility before loading weights).
TrainState ReadTrainState(const std::filesystem::path& path);

// Loads weights and optimiser state; throws CheckpointError when the file is corrupt, or when
// its model options differ from `expected_model_options` (if non-empty).
TrainState LoadCheckpoint(const std::filesystem::path& path,
                          torch::nn::Module& model,
                          torch::optim::Optimizer& optimizer,
                          const std::string& expected_model_options);

// The newest "step_%08d.ckpt"/"epoch_%04d.ckpt" in `dir` by global step, or empty.
std::filesystem::path LatestCheckpoint(const std::filesystem::path& dir);

}  // namespace m3vs::train
