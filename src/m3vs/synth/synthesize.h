// Writes synthetic multi-scan datasets with exact ground truth in the DTU layouts (see
// docs/synthetic-scenes.md and src/m3vs/io/layout.h):
//   layout kTraining: OUT is a DTU training root (Cameras/, Rectified/, Depths/, *.txt lists)
//   layout kScan:     OUT/scanN/ are test-layout scans (images, cams, pair.txt, depth_gt, gt/)
//   layout kBoth:     OUT/dtu_training/ (training root) and OUT/dtu_testing/scanN/
// Scan N is the same scene in both layouts (the scene depends on (seed, N) only).
#pragma once

#include <cstdint>
#include <filesystem>
#include <string>
#include <vector>

#include "m3vs/synth/ground_truth.h"
#include "m3vs/synth/render.h"
#include "m3vs/synth/rig.h"
#include "m3vs/synth/scene.h"

namespace m3vs::synth {

enum class SynthLayout { kScan, kTraining, kBoth };
SynthLayout ParseSynthLayout(const std::string& name);  // "scan", "training", "both"

struct SynthOptions {
  SynthLayout layout = SynthLayout::kBoth;
  int num_scans = 1;  // scans scan<first_scan> ... scan<first_scan + num_scans - 1>
  int first_scan = 1;
  uint64_t seed = 1;  // everything (scenes, lights, textures) is a function of the seed
  int width = 1600;   // scan-layout image size (K = DTU's full-res K scaled)
  int height = 1200;
  int train_width = 640;       // training-layout image size (DTU: 640x512; multiples of 4,
  int train_height = 512;      // at most 800x600); depth maps are 1/4 of it (160x128)
  int scan_light = 3;          // lighting condition of the scan-layout images (0..6)
  int jpeg_quality = 95;       // scan-layout images/%08d.jpg
  int val_scans = -1;          // training lists: the last scans go to val.txt/test.txt;
  int test_scans = -1;         // -1 = auto (num_scans / 5, at least 1 each when num_scans >= 3)
  bool write_depth_gt = true;  // scan layout: full-resolution depth_gt/%08d.pfm
  double gt_spacing = 0.2;     // GT point spacing, mm (DTU: 0.2)
  int64_t max_gt_points = 3000000;  // cap: the spacing grows when the objects need more points
  double score_spacing = 3.0;       // spacing of the surface samples that score view pairs, mm
  // DTU's depth line "425.0 2.5" with interval_scale 1.06 and D = 192: GT depth outside
  // [depth_min, depth_min + 2.5 * 1.06 * 191] = [425, 931.15] mm is written as 0.
  double depth_min = 425.0;
  double depth_interval = 2.5;
  double interval_scale = 1.06;
  int depth_num = 192;
  int threads = 0;       // <= 0: every core
  bool progress = true;  // progress bar on stderr
  SceneOptions scene;
  RigOptions rig;
  RenderOptions render;
  ObsMaskOptions obs_mask;

  void Check() const;
  std::string ToString() const;
  DepthRange ValidDepthRange() const;
  cv::Size ScanImageSize() const { return {width, height}; }
  cv::Size TrainingImageSize() const { return {train_width, train_height}; }
  // The scan names ("scan1", ...) and the training split lists.
  std::vector<std::string> ScanNames() const;
  void Splits(std::vector<std::string>* train,
              std::vector<std::string>* val,
              std::vector<std::string>* test) const;
};

struct SynthScanSummary {
  std::string name;
  int num_objects = 0;
  int64_t num_gt_points = 0;
  double gt_spacing = 0.0;            // effective spacing (>= options.gt_spacing when capped)
  double valid_depth_fraction = 0.0;  // of the scan-layout depth_gt (or training) pixels
};

struct SynthResult {
  std::filesystem::path training_root;            // empty unless written
  std::vector<std::filesystem::path> scan_roots;  // empty unless written
  std::vector<SynthScanSummary> scans;
  double seconds = 0.0;
};

SynthResult Synthesize(const SynthOptions& options, const std::filesystem::path& out);

// The cameras of the scan layout (ScanImageSize(), DTU K scaled) and of the training images
// (TrainingImageSize(), DTU's 0.5 + centre-crop construction), in view order, with the DTU depth
// line (depth_min, depth_interval: 2 numbers) that their cam.txt files get.
std::vector<io::MvsCamera> ScanCameras(const SynthOptions& options);
std::vector<io::MvsCamera> TrainingImageCameras(const SynthOptions& options);

// The scene of one scan (scan = the N in "scanN").
Scene ScanScene(const SynthOptions& options, int scan);

}  // namespace m3vs::synth
