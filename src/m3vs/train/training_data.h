// The datasets a TrainConfig names: data.root (read as data.format says: a DTU training layout
// with its list files, a scan folder / collection, or BlendedMVS) and data.scans (unsupervised:
// no GT), mixed by data.scans_weight. `m3vs train` builds its training and validation sources
// from these, through data::OpenDataset (data/open_dataset.h).
// Not part of the LibTorch-only build (the data module needs OpenCV).
#pragma once

#include <memory>
#include <optional>
#include <string>

#include "m3vs/data/dataset.h"
#include "m3vs/data/open_dataset.h"
#include "m3vs/train/train_config.h"

namespace m3vs::train {

// data.format as the data module's enum.
data::DatasetFormat ToDatasetFormat(DataFormat format);

struct TrainingData {
  std::shared_ptr<data::MvsDataset> dataset;
  std::string description;  // recorded in the checkpoints
};

// The training samples (data.views views each): data.root and/or data.scans.
// * DTU training layout root: the scans of the data.train_list file (data::FindListFile; any
//   name); "all" (when no such file exists) = every Rectified/<scan>_train folder. DataError
//   naming the paths tried when the list is not found.
// * Scan collection root: the listed scan folders of the collection when the list file is
//   found, else all of them. A single scan folder root: that scan (lists do not apply).
// * BlendedMVS root (data.format=blendedmvs): the scenes of data.train_list (e.g.
//   BlendedMVS_training.txt), hypotheses fitted to each cam's depth range; DataError when the
//   list is not found.
TrainingData MakeTrainingData(const TrainConfig& c);

// The validation samples (data.val_views views, GT depth, data.scans not used): data.root's
// data.val_list, read exactly as found by data::FindListFile. nullopt (logged) when there is no
// validation: data.root or data.val_list empty, the list file not found, or a single scan root.
std::optional<TrainingData> MakeValidationData(const TrainConfig& c);

}  // namespace m3vs::train
