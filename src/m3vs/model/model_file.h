// One loader for every weights file m3vs reads (docs/model.md, "Checkpoints"). The format is told
// from the file's contents, never by trying loaders in turn:
// * kModelCheckpoint: model::SaveCheckpoint's torch::serialize archive, the weights plus the
//   model options string under "m3vs_options" (the shipped models).
// * kTrainingCheckpoint: train::SaveCheckpoint's archive: sub-archives "model" and "optimizer",
//   the format version "m3vs_format" and the model options string "model_options".
// * kStateDict: a zip-format pickle of a dict {name: tensor} in the release's naming
//   (tools/export_release_state_dict.py).
// A torch::serialize archive is a TorchScript zip (it has code/ and constants.pkl records); a
// pickle is a zip with data.pkl alone. Anything else is a CheckpointError naming the path. Before
// LibTorch reads a file, model/zip_check.h checks its zip container, pickles and TorchScript
// sources, and every exception LibTorch throws becomes a CheckpointError (docs/reliability.md,
// "Fuzzing").
#pragma once

#include <torch/nn/module.h>
#include <torch/serialize/input-archive.h>

#include <filesystem>
#include <string>

#include "m3vs/model/m3vsnet.h"

namespace m3vs::model {

enum class ModelFileFormat { kModelCheckpoint, kTrainingCheckpoint, kStateDict };

// "model checkpoint", "training checkpoint", "state dict".
const char* ToString(ModelFileFormat format);

// The format of `path`, from its zip records and archive keys. IoError when the file is missing
// or unreadable; CheckpointError (naming the path) for a truncated or corrupt zip, random bytes,
// or a zip that is none of the three.
ModelFileFormat DetectModelFileFormat(const std::filesystem::path& path);

// A model from any of the three formats, on CPU, in eval mode (as LoadCheckpoint); callers that
// train call train(). Options: from the file for a model checkpoint; for a training checkpoint
// its stored feature_net, normal_depth and alpha1 over `fallback` (whose runtime knobs, e.g.
// precision and tiling, are kept); `fallback` for a state dict. Throws IoError / CheckpointError.
M3vsNet LoadAnyModel(const std::filesystem::path& path, const M3vsNetOptions& fallback = {});

// The checks DetectModelFileFormat runs before LibTorch parses `path` (model/zip_check.h: the zip
// container, every pickle, the TorchScript sources): for readers that call LibTorch themselves
// (train/checkpoint.cc). IoError / CheckpointError naming `path`.
void CheckModelFileContainer(const std::filesystem::path& path);

// CheckpointError naming `path` and `name` unless `tensor` is a strided CPU tensor whose elements
// lie inside its storage: LibTorch's unpickler takes a file's sizes, strides and offset as they
// are, so a hostile file can describe a tensor larger than the bytes it stores.
void CheckTensorStorage(const std::filesystem::path& path,
                        const std::string& name,
                        const at::Tensor& tensor);

// Copies the parameters and buffers stored in `archive` (as torch::nn::Module::save wrote them)
// into `module`, checking that every one exists with the module's shape (Module::load accepts
// other shapes silently). CheckpointError naming `path` and the tensor otherwise.
void LoadModuleWeights(torch::nn::Module& module,
                       torch::serialize::InputArchive& archive,
                       const std::filesystem::path& path);

}  // namespace m3vs::model
