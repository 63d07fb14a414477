// Model weights on disk.
//
// 1. State dicts in the release's naming: a zip-format pickle of a plain dict {name: tensor}
//    (Python: torch.save(dict(state_dict), path)); tools/export_release_state_dict.py converts a
//    released .ckpt ({'epoch', 'model', 'optimizer'}) to it. Names may carry DataParallel's
//    "module." prefix.
// 2. Native checkpoints (torch::serialize archive): the weights plus the model options as the
//    string M3vsNetOptions::ToString() under the key "m3vs_options", so a model with the same
//    options can be rebuilt from the file alone.
// model_file.h LoadAnyModel reads either, and training checkpoints, telling them apart by content.
#pragma once

#include <ATen/core/Tensor.h>
#include <torch/nn/module.h>

#include <filesystem>
#include <string>
#include <utility>
#include <vector>

#include "m3vs/model/m3vsnet.h"

namespace m3vs::model {

using StateDict = std::vector<std::pair<std::string, at::Tensor>>;

// Parameters and buffers of `module` with their dotted names, in registration order (CPU copies
// are NOT made; tensors share storage with the module).
StateDict GetStateDict(const torch::nn::Module& module);

// Reads a pickled dict of tensors. Throws IoError (unreadable) or CheckpointError (not a dict of
// string -> tensor). Every reader here first runs CheckModelFileContainer (model_file.h: the
// zip, pickle and TorchScript checks) and checks each tensor against its storage, so a hostile
// file is a CheckpointError, never a crash inside LibTorch.
StateDict ReadStateDict(const std::filesystem::path& path);
// Writes a state dict as a zip-format pickle that Python's torch.load reads as a dict (atomic).
void WriteStateDict(const std::filesystem::path& path, const StateDict& state_dict);

// Copies `state_dict` into `module` (strict): every key must exist with the same shape, and every
// parameter/buffer of the module must be given. A common "module." prefix is stripped. Throws
// CheckpointError listing missing, unexpected and mismatched keys. Tensors are converted to the
// module's dtype and device.
void LoadStateDict(torch::nn::Module& module, const StateDict& state_dict);

// Native checkpoints with options (atomic write). `provenance` (optional) says how the weights
// were made: the training config and data, stored under "m3vs_provenance".
void SaveCheckpoint(const std::filesystem::path& path,
                    M3vsNet& model,
                    const std::string& provenance = "");
// The provenance text of a native checkpoint ("" when it has none). Throws CheckpointError.
std::string ReadCheckpointProvenance(const std::filesystem::path& path);
// Rebuilds a model with the stored options and weights, on CPU, in eval mode (BatchNorm uses its
// running statistics): loading is for inference; a caller that trains calls train() itself.
// Throws IoError / CheckpointError.
M3vsNet LoadCheckpoint(const std::filesystem::path& path);

}  // namespace m3vs::model
