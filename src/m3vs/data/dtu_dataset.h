// DTU in MVSNet's training layout (io/layout.h TrainingLayout; M3VSNet datasets/dtu_yao.py):
// one sample per (scan, reference view, light), scans in list order, then pair.txt reference
// order, then lights; sources = the first V - 1 of pair.txt, all with the reference's light.
// Images 640x512; the shared Cameras/train cams hold K for the 160x128 grid, so K is multiplied
// by 4 (fx, fy, cx, cy) to refer to the images, then follows any resize/crop. GT depth
// Depths/scanN_train/depth_map_%04d.pfm (160x128) gives depth_gt at (H/4, W/4).
#pragma once

#include <filesystem>
#include <map>
#include <string>
#include <vector>

#include "m3vs/data/dataset.h"
#include "m3vs/io/layout.h"

namespace m3vs::data {

struct DtuTrainingOptions {
  std::filesystem::path root;      // the dtu_training folder (Cameras/, Rectified/, Depths/)
  std::string split = "train";     // list file root/<split>.txt (train, val, test); "all" = every
                                   // Rectified/<scan>_train folder
  std::vector<std::string> scans;  // if non-empty, used instead of the list file
  // If non-empty (and `scans` is empty), the scan list read instead of root/<split>.txt: any
  // name, anywhere (the training config's data.train_list / data.val_list).
  std::filesystem::path list_file;
  std::vector<int> lights = {0, 1, 2, 3, 4, 5, 6};  // all 7 lighting conditions
  MaskRule mask_rule = MaskRule::kDepthRange;       // M3VSNet's range mask
  ViewOptions views;  // V = 3, D = 192, interval_scale = 1.06; resolution: no resize

  void Check() const;
  std::string ToString() const;
};

class DtuTrainingDataset : public MvsDataset {
 public:
  // Reads the list, pair.txt and the 49 (or however many) cams; checks that each scan's
  // Rectified folder exists (IoError naming it).
  explicit DtuTrainingDataset(DtuTrainingOptions options);

  int64_t size() const override { return static_cast<int64_t>(items_.size()); }
  MvsSample Get(int64_t index) const override;
  std::string Describe(int64_t index) const override;

  const DtuTrainingOptions& options() const { return options_; }
  const std::vector<std::string>& scans() const { return scans_; }

 private:
  struct Item {
    int scan;  // index into scans_
    int ref;   // view id
    int light;
    std::vector<int> sources;
  };

  const DtuTrainingOptions options_;
  io::TrainingLayout layout_;
  std::vector<std::string> scans_;
  std::map<int, io::MvsCamera> cams_;  // view id -> cam (K at the 1/4 grid, as stored)
  std::vector<Item> items_;
};

}  // namespace m3vs::data
