// Paths of the two DTU layouts that every m3vs tool reads and writes.
//
// Training layout (MVSNet's dtu_training), view ids 0-based except the 1-based image index:
//   Cameras/pair.txt, Cameras/train/%08d_cam.txt (K at the 1/4 depth grid, 160x128)
//   Rectified/scanN_train/rect_%03d_%d_r5000.png (view+1, light 0..6; 640x512)
//   Depths/scanN_train/depth_map_%04d.pfm, depth_visual_%04d.png (160x128)
//   lists: train.txt, val.txt, test.txt (one scan name per line, e.g. "scan1")
// Scan ("test") layout: scanN/images/%08d.jpg, scanN/cams/%08d_cam.txt, scanN/pair.txt, plus for
//   synthetic scans scanN/depth_gt/%08d.pfm, scanN/gt/points.ply, scanN/gt/ObsMask.mat,
//   scanN/gt/Plane.mat.
// Depth-output layout (DEPTHS, what `m3vs infer` writes and fusion / evaluation read), see
//   DepthsLayout below and docs/formats.md.
#pragma once

#include <filesystem>
#include <string>
#include <vector>

namespace m3vs::io {

struct TrainingLayout {
  std::filesystem::path root;

  std::filesystem::path PairPath() const;
  std::filesystem::path CameraPath(int view) const;
  std::filesystem::path ImagePath(const std::string& scan, int view, int light) const;
  std::filesystem::path DepthPath(const std::string& scan, int view) const;
  std::filesystem::path DepthMaskPath(const std::string& scan, int view) const;
  std::filesystem::path ListPath(const std::string& split) const;  // split: train, val, test
};

struct ScanLayout {
  std::filesystem::path root;  // the scan folder itself

  std::filesystem::path PairPath() const;
  std::filesystem::path CameraPath(int view) const;
  // images/%08d.jpg; if that does not exist but a .png of the same stem does, the .png.
  std::filesystem::path ImagePath(int view) const;
  std::filesystem::path GtDepthPath(int view) const;
  std::filesystem::path GtPointsPath() const;
  std::filesystem::path ObsMaskPath() const;
  std::filesystem::path PlanePath() const;
};

// The depth-output folder DEPTHS; every module spells its paths through this struct:
//   depth_est/%08d.pfm              (H_d, W_d) Pf depth, <= 0 = none
//   confidence/%08d.pfm             (H_d, W_d) Pf photometric confidence in [0, 1]
//   normal/%08d.pfm                 (H_d, W_d, 3) PF camera-frame unit normals
//   cams/%08d_cam.txt               the depth map's camera: the scan cam as the network saw it
//                                   (after the dataset's resize and crop), K scaled to the
//                                   W_d x H_d grid; same extrinsic and depth range line
//   preview/%08d_depth.png, %08d_confidence.png, cloud.png   colour previews
// Older folders have no cams/ (readers then fall back to guessing the scale from the sizes).
struct DepthsLayout {
  std::filesystem::path root;  // the DEPTHS folder itself

  std::filesystem::path DepthDir() const;       // depth_est/
  std::filesystem::path ConfidenceDir() const;  // confidence/
  std::filesystem::path NormalDir() const;      // normal/
  std::filesystem::path CameraDir() const;      // cams/
  std::filesystem::path PreviewDir() const;     // preview/
  std::filesystem::path DepthPath(int view) const;
  std::filesystem::path ConfidencePath(int view) const;
  std::filesystem::path NormalPath(int view) const;
  std::filesystem::path CameraPath(int view) const;
  std::filesystem::path DepthPreviewPath(int view) const;       // preview/%08d_depth.png
  std::filesystem::path ConfidencePreviewPath(int view) const;  // preview/%08d_confidence.png
  std::filesystem::path CloudPreviewPath() const;               // preview/cloud.png
  // The view ids of the depth_est/%08d.pfm files (exactly 8 digits), ascending; empty when
  // depth_est/ does not exist.
  std::vector<int> ListViews() const;
};

// "%08d": the zero-padded stem of every per-view file name (cams, images, depth maps).
std::string ViewFileStem(int view);

enum class LayoutKind { kTraining, kScan, kScanCollection, kUnknown };
// Recognises a layout: Cameras/ + Rectified/ -> training; cams/ + pair.txt -> scan; a folder of
// scan folders -> collection.
LayoutKind DetectLayout(const std::filesystem::path& path);
// "training", "scan", "scan collection", "unknown".
std::string ToString(LayoutKind kind);

// The scan folders of a collection (direct subfolders that are scans), sorted by name with
// numbers in natural order (scan2 before scan10).
std::vector<std::filesystem::path> ListScanFolders(const std::filesystem::path& collection);
// The scan names of a training layout: the folders Rectified/<name>_train, naturally sorted.
std::vector<std::string> ListTrainingScans(const TrainingLayout& layout);

}  // namespace m3vs::io
