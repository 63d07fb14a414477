// Depth inference over scan folders (m3vs infer): for every reference view of a dataset, run
// M3VSNet and write the maps that fusion reads (io::DepthsLayout, docs/formats.md):
//   OUT/depth_est/%08d.pfm   (H/4, W/4) depth (initial or normal-refined, see DepthOutput)
//   OUT/confidence/%08d.pfm  (H/4, W/4) photometric confidence in [0, 1]
//   OUT/normal/%08d.pfm      (H/4, W/4, 3) camera-frame unit normals (toward the camera)
//   OUT/cams/%08d_cam.txt    the depth map's camera: the scan cam after the dataset's resize and
//                            crop, K scaled to (W/4, H/4); same extrinsic and depth range line
//   OUT/preview/%08d_depth.png, %08d_confidence.png  colour previews (optional)
// (H, W) is the network input (the image after data::ResolutionOptions). With several scans,
// each scan's maps go to OUT/<scan>/...
#pragma once

#include <cstdint>
#include <filesystem>
#include <string>

#include "m3vs/data/dataset.h"
#include "m3vs/model/m3vsnet.h"

namespace m3vs::infer {

enum class DepthOutput {
  kInitial,  // soft-argmin depth (what the release's eval.py writes)
  kRefined,  // normal-depth refined depth (paper §3.2)
};
DepthOutput ParseDepthOutput(const std::string& name);  // "initial" / "refined"
const char* DepthOutputName(DepthOutput output);

struct InferOptions {
  std::string device = "cpu";                            // "cpu", "cuda", "cuda:1"
  model::Precision precision = model::Precision::kAuto;  // bf16 U-Net where native (precision.h)
  int64_t tile_size = 0;     // M3vsNetOptions::tile_size (0 = whole image)
  int64_t depth_chunk = 16;  // M3vsNetOptions::depth_chunk
  DepthOutput depth_output = DepthOutput::kInitial;
  bool write_normals = true;   // normal/ (needs the model's normal_depth)
  bool write_previews = true;  // preview/*.png
  bool show_progress = true;

  void Check() const;
  std::string ToString() const;
};

// Loads a model for inference from any of: an m3vs model checkpoint (model::SaveCheckpoint), a
// training checkpoint (train::SaveCheckpoint; options from its model options), or a release-style
// state dict (tools/export_release_state_dict.py; options = `fallback`). Throws CheckpointError /
// IoError.
model::M3vsNet LoadInferenceModel(const std::filesystem::path& path,
                                  const model::M3vsNetOptions& fallback = {});

struct InferSummary {
  int64_t views = 0;     // reference views written
  double seconds = 0;    // wall time of the whole run
  int64_t peak_rss = 0;  // bytes (process peak)
  std::string ToString() const;
};

// Runs `net` (switched to eval mode, moved to options.device, runtime options set from
// `options`) on every sample of `dataset` and writes the maps under `out_dir`, or under
// out_dir/<sample.scan> when `per_scan_folders`. Files are written atomically.
InferSummary InferDataset(model::M3vsNet& net,
                          const data::MvsDataset& dataset,
                          const std::filesystem::path& out_dir,
                          const InferOptions& options,
                          bool per_scan_folders = false);

}  // namespace m3vs::infer
