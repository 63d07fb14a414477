// The datasets a TrainConfig names: data.root (a DTU training layout with its list files, or a
// scan folder / collection) and data.scans (unsupervised: no GT), mixed by data.scans_weight.
// `m3vs train` builds its training and validation sources from these.
// Not part of the LibTorch-only build (the data module needs OpenCV).
#pragma once

#include <filesystem>
#include <memory>
#include <optional>
#include <string>
#include <vector>

#include "m3vs/data/dataset.h"
#include "m3vs/train/train_config.h"

namespace m3vs::train {

// Where the scan list `list` (data.train_list / data.val_list) is: the path as given (absolute,
// or relative to the current directory) if that file exists, else `root` / list. nullopt when
// neither exists; `tried` (optional) receives the paths looked at, in order.
std::optional<std::filesystem::path> FindListFile(
    const std::string& list,
    const std::filesystem::path& root,
    std::vector<std::filesystem::path>* tried = nullptr);

struct TrainingData {
  std::shared_ptr<data::MvsDataset> dataset;
  std::string description;  // recorded in the checkpoints
};

// The training samples (data.views views each): data.root and/or data.scans.
// * DTU training layout root: the scans of the data.train_list file (FindListFile; any name);
//   "all" (when no such file exists) = every Rectified/<scan>_train folder. DataError naming the
//   paths tried when the list is not found.
// * Scan collection root: the listed scan folders of the collection when the list file is
//   found, else all of them. A single scan folder root: that scan (lists do not apply).
TrainingData MakeTrainingData(const TrainConfig& c);

// The validation samples (data.val_views views, GT depth, data.scans not used): data.root's
// data.val_list, read exactly as found by FindListFile. nullopt (logged) when there is no
// validation: data.root or data.val_list empty, the list file not found, or a single scan root.
std::optional<TrainingData> MakeValidationData(const TrainConfig& c);

}  // namespace m3vs::train
