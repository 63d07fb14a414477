// Loading fusion inputs from disk and writing its outputs.
//
//   SCAN   (io::ScanLayout): cams/%08d_cam.txt, images/%08d.jpg|png, pair.txt
//   DEPTHS (io::DepthsLayout): depth_est/%08d.pfm (Pf), confidence/%08d.pfm (Pf, optional
//           folder), normal/%08d.pfm (PF, camera-frame normals, optional folder),
//           cams/%08d_cam.txt (the depth map's camera, K at its resolution; optional folder)
// (the layout that `m3vs infer` writes; MVSNet_pytorch / M3VSNet eval.py write it without cams/).
#pragma once

#include <filesystem>
#include <vector>

#include "m3vs/fusion/depth_fusion.h"
#include "m3vs/io/mvsnet_cam.h"

namespace m3vs::fusion {

struct FusionLoadOptions {
  bool load_images = true;   // colour the points (needs images/)
  bool load_normals = true;  // use normal/ when that folder exists
  int num_sources = 10;      // sources per view to load (<= 0: all), as FusionOptions
  int threads = 0;           // <= 0: every core
  bool show_progress = true;

  void Check() const;
  std::string ToString() const;
};

struct FusionInputs {
  io::PairFile pairs;
  std::vector<FusionView> views;   // every reference view of pairs and its first num_sources
  bool has_confidence = false;     // confidence/ existed
  bool has_normals = false;        // normal/ existed and was loaded
  bool has_depth_cameras = false;  // cams/ existed: every view has its depth_camera
};

// Reads pair.txt, the cameras, depth maps (and confidence, normals, depth-map cameras, images) of
// every view that the fusion will touch. A missing confidence/ folder disables the photometric
// mask (with a warning); a missing DEPTHS/cams/ folder leaves FusionView::depth_camera unset, so
// the depth-grid scale is guessed from the sizes (one warning naming the folder). A missing file
// inside an existing folder is a DataError, as is a missing depth map, camera or image (the image
// is required even without colours: its size is the resolution that cam.txt's K refers to), or a
// depth-map camera whose extrinsic differs from SCAN's. Throws IoError/FormatError from the
// readers.
FusionInputs LoadFusionInputs(const std::filesystem::path& scan_dir,
                              const std::filesystem::path& depth_dir,
                              const FusionLoadOptions& options);

// Writes <dir>/%08d_photo.png, %08d_geo.png, %08d_final.png (8-bit, 255 = pass), atomically.
void WriteFusionMasks(const std::filesystem::path& dir, const std::vector<ViewMasks>& masks);

}  // namespace m3vs::fusion
