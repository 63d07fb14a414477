// MVSNet camera files (cam.txt) and view-selection files (pair.txt).
//
// cam.txt, parsed by whitespace tokens (29, 30 or 31 in total):
//   extrinsic  E (4x4, row-major, world->camera)  intrinsic  K (3x3, row-major)
//   depth_min depth_interval [depth_num [depth_max]]
// Pixel centres are at integer coordinates; there is never a half-pixel shift.
// FormatError (with the line of the offending token) for: another token count, a wrong keyword,
// a non-number or non-finite number, a last extrinsic row other than 0 0 0 1.
//
// pair.txt: N, then N blocks "ref_id" / "n src_id score src_id score ..." (n may be 0).
// FormatError for negative or oversized counts, duplicate reference ids, trailing tokens.
// See docs/formats.md.
#pragma once

#include <Eigen/Core>
#include <filesystem>
#include <optional>
#include <string>
#include <utility>
#include <vector>

namespace m3vs::io {

struct MvsCamera {
  Eigen::Matrix4d cam_from_world = Eigen::Matrix4d::Identity();  // E: X_cam = E * [X_world; 1]
  Eigen::Matrix3d K = Eigen::Matrix3d::Identity();               // intrinsics, pixels
  double depth_min = 0.0;                                        // first hypothesis (scene units)
  double depth_interval = 0.0;                                   // hypothesis step
  std::optional<double> depth_num;                               // 30/31-token files
  std::optional<double> depth_max;                               // 31-token files

  // The camera centre in world coordinates, C = -R^T t.
  Eigen::Vector3d Center() const;
  // K scaled by (sx, sy) (rows 0 and 1), then shifted by the crop offset (cx -= x0, cy -= y0).
  MvsCamera Scaled(double sx, double sy) const;
  MvsCamera Cropped(double x0, double y0) const;
  // True when both extrinsics agree within tolerance * max(1, largest |element|) (the same view:
  // a depth map's camera beside its scan camera).
  bool SamePose(const MvsCamera& other, double tolerance = 1e-6) const;
};

// Parses `text` (the content of `path`; `path` is only used in error messages).
MvsCamera ParseMvsCamera(const std::string& text, const std::filesystem::path& path);
MvsCamera ReadMvsCamera(const std::filesystem::path& path);
// Writes atomically, in the layout above; depth_num/depth_max only when set.
void WriteMvsCamera(const std::filesystem::path& path, const MvsCamera& camera);

struct ViewPair {
  int ref_id = 0;
  std::vector<std::pair<int, double>> sources;  // (src_id, score), in file order (best first)
};

struct PairFile {
  std::vector<ViewPair> views;
  // The entry for `ref_id`, or nullptr.
  const ViewPair* Find(int ref_id) const;
};

PairFile ParsePairFile(const std::string& text, const std::filesystem::path& path);
PairFile ReadPairFile(const std::filesystem::path& path);
void WritePairFile(const std::filesystem::path& path, const PairFile& pairs);

}  // namespace m3vs::io
