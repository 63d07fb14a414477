// The dataset a data root names: which class reads it (DTU training layout, scan folders,
// BlendedMVS), which scan list applies, and unsupervised scan folders mixed in. `m3vs train`
// (train/training_data.h) builds its training and validation sets through OpenDataset.
#pragma once

#include <cstdint>
#include <filesystem>
#include <memory>
#include <optional>
#include <string>
#include <vector>

#include "m3vs/data/dataset.h"

namespace m3vs::data {

// How `root` is read.
enum class DatasetFormat {
  kAuto,         // io::DetectLayout: a DTU training layout, a scan folder or a scan collection
  kDtuTraining,  // MVSNet's DTU training layout (DtuTrainingDataset)
  kScans,        // a scan folder or a collection of them (ScanDataset)
  kBlendedMvs,   // BlendedMVS (BlendedMvsDataset): root/PID/{blended_images,cams,...}
};
// "auto", "dtu", "scans", "blendedmvs"; InvalidArgument naming the accepted words otherwise.
DatasetFormat ParseDatasetFormat(const std::string& name);
const char* ToString(DatasetFormat format);

// Where the scan list `list` is: the path as given (absolute, or relative to the current
// directory) if that file exists, else `root` / list. nullopt when neither exists; `tried`
// (optional) receives the paths looked at, in order.
std::optional<std::filesystem::path> FindListFile(
    const std::string& list,
    const std::filesystem::path& root,
    std::vector<std::filesystem::path>* tried = nullptr);

struct OpenDatasetOptions {
  std::filesystem::path root;  // the data root; may be empty when `scans` is set
  DatasetFormat format = DatasetFormat::kAuto;
  // The scan list of `root` (FindListFile; any name). DTU layout: its scans ("all", when no such
  // file exists: every Rectified/<scan>_train folder); scan collection: the listed scan folders
  // (all of them when the file is not found); BlendedMVS: its scenes. A single scan folder
  // ignores it.
  std::string list = "train.txt";
  // True (training): a list that is not found is a DataError naming the paths tried (except for
  // a scan collection, which then uses all its scans). False (validation): OpenDataset returns
  // no dataset (logged) when the list is empty or not found, or `root` is a single scan.
  bool required = true;
  ViewOptions views;  // for `root`; BlendedMVS always fits the hypotheses to the depth range
  // Unsupervised scan folders (or collections) mixed with `root`'s samples: no GT is read, and
  // they may be cropped. scans_weight is their share of an epoch when `root` is set too.
  std::vector<std::filesystem::path> scans;
  double scans_weight = 0.5;
  int crop_width = 0, crop_height = 0;  // crops of the scans' images (0 = whole images)
  int crops_per_view = 1;
  uint64_t crop_seed = 1;

  void Check() const;
  std::string ToString() const;
};

struct OpenedDataset {
  std::shared_ptr<MvsDataset> dataset;  // null only when !required and nothing applies
  // What a checkpoint records: "ROOT: N samples" for the root, the scans' DescribeData() lines,
  // and "mixed: A + B samples per epoch" when both are mixed; one line each.
  std::string description;
};

// Builds the dataset of `options` (Check()ed first). DataError for a root that is no known
// layout (or not of the format named), a required list that is not found, or neither root nor
// scans when required; the datasets' own IoError / FormatError / DataError for broken folders.
OpenedDataset OpenDataset(const OpenDatasetOptions& options);

}  // namespace m3vs::data
