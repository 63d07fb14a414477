// Scan folders (io/layout.h ScanLayout): DTU test, Tanks and Temples, COLMAP imports, synthetic
// scans. Every view of pair.txt with at least one source is a reference (pair.txt order, scans in
// the given order); sources = the first V - 1 of its list (padded by repetition). The cams hold K
// for the stored images. Optional GT depth: depth_gt/%08d.pfm at any resolution covering the
// image, resampled to (H/4, W/4). DTU test preset: resolution.bottom_crop = 16 (1600x1184).
#pragma once

#include <filesystem>
#include <map>
#include <string>
#include <vector>

#include "m3vs/data/dataset.h"
#include "m3vs/io/layout.h"

namespace m3vs::data {

struct ScanDatasetOptions {
  // Scan folders; a folder of scan folders (io::DetectLayout kScanCollection) expands to its
  // scans in natural order.
  std::vector<std::filesystem::path> scans;
  MaskRule mask_rule = MaskRule::kPositive;  // kPositive or kDepthRange
  ViewOptions views;  // V = 3 (M3VSNet eval.py), D = 192, interval_scale = 1.06
  // Training on crops (views.resolution.crop_width/height > 0): every reference gives this many
  // samples, each with its own crop window (the same window in all V views), drawn uniformly
  // from a generator seeded by (crop_seed, scan, reference, k): the same samples on every run.
  int crops_per_view = 1;
  uint64_t crop_seed = 1;

  void Check() const;
  std::string ToString() const;
};

class ScanDataset : public MvsDataset {
 public:
  // Reads every scan's pair.txt and cams (IoError/FormatError naming the file). DataError naming
  // the scan (and view) for a scan with no reference that has a source, or a reference or source
  // cam whose depth range is empty (interval <= 0 or depth_max <= depth_min).
  explicit ScanDataset(ScanDatasetOptions options);

  int64_t size() const override { return static_cast<int64_t>(items_.size()); }
  MvsSample Get(int64_t index) const override;
  std::string Describe(int64_t index) const override;

  // The scan folders after expansion, and each sample's (scan index, reference view).
  const std::vector<std::filesystem::path>& scan_dirs() const { return scan_dirs_; }
  int ScanOf(int64_t index) const { return items_.at(index).scan; }
  // "castle-p30: 30 references (/data/castle-p30)" lines: what a checkpoint records.
  std::string DescribeData() const;

 private:
  struct Item {
    int scan;
    int ref;
    std::vector<int> sources;
    double crop_u = 0.5, crop_v = 0.5;
  };

  const ScanDatasetOptions options_;
  std::vector<std::filesystem::path> scan_dirs_;
  std::vector<std::map<int, io::MvsCamera>> cams_;  // per scan: view id -> cam
  std::vector<Item> items_;
};

}  // namespace m3vs::data
