// BlendedMVS (YoYo000/BlendedMVS; docs/data.md):
//   root/<list file> (one PID per line), root/PID/blended_images/%08d.jpg (or %08d_masked.jpg),
//   root/PID/cams/%08d_cam.txt (K for the images, 4-number depth line), root/PID/cams/pair.txt,
//   root/PID/rendered_depth_maps/%08d.pfm (image resolution, 0 = empty).
// One sample per (scene, reference view with sources and a valid depth range); references with
// depth_min <= 0 or depth_max <= depth_min are skipped (as the MVSNet TF trainer does). The
// hypotheses fit the range: depth_min + k (depth_max - depth_min) / (D - 1).
#pragma once

#include <filesystem>
#include <map>
#include <string>
#include <vector>

#include "m3vs/data/dataset.h"

namespace m3vs::data {

struct BlendedMvsOptions {
  std::filesystem::path root;                         // dataset_low_res (or the high-res set)
  std::string list_file = "BlendedMVS_training.txt";  // or validation_list.txt, BlendedMVS.txt
  std::vector<std::string> scenes;                    // if non-empty, used instead of the list
  bool masked_images = false;                         // read %08d_masked.jpg instead
  MaskRule mask_rule = MaskRule::kPositive;           // kPositive or kDepthRange
  ViewOptions views = {3, 128, 1.0, DepthSampling::kFitRange};  // V, D, interval_scale, sampling

  void Check() const;
  std::string ToString() const;
};

class BlendedMvsDataset : public MvsDataset {
 public:
  explicit BlendedMvsDataset(BlendedMvsOptions options);

  int64_t size() const override { return static_cast<int64_t>(items_.size()); }
  MvsSample Get(int64_t index) const override;
  std::string Describe(int64_t index) const override;

  // References skipped for an invalid depth range (over all scenes).
  int num_skipped() const { return num_skipped_; }

  std::filesystem::path ImagePath(const std::string& scene, int view) const;
  std::filesystem::path CameraPath(const std::string& scene, int view) const;
  std::filesystem::path DepthPath(const std::string& scene, int view) const;

 private:
  struct Item {
    int scene;
    int ref;
    std::vector<int> sources;
  };

  const BlendedMvsOptions options_;
  std::vector<std::string> scenes_;
  std::vector<std::map<int, io::MvsCamera>> cams_;
  std::vector<Item> items_;
  int num_skipped_ = 0;
};

}  // namespace m3vs::data
