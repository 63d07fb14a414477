// COLMAP model + undistorted images -> m3vs scan folder (images/%08d.jpg, cams/%08d_cam.txt,
// pair.txt, image_ids.txt), after MVSNet's mvsnet/colmap2mvsnet.py (docs/colmap.md).
//
// * Only SIMPLE_PINHOLE and PINHOLE cameras are accepted. Any other model means the images are
//   still distorted; the import refuses (DataError) and tells the user to run
//   `colmap image_undistorter` first and import its output (DENSE/sparse + DENSE/images). m3vs
//   never undistorts images itself, so the cams always describe the pixels that are written.
// * Views are re-indexed by ascending COLMAP image id (0, 1, ...; CasMVSNet's variant; the
//   original assumes ids 1..N). image_ids.txt records "mvs_index image_id name" per view.
// * K = [fx 0 cx; 0 fy cy; 0 0 1] (f models: fx = fy = f), copied without any half-pixel shift
//   (the MVSNet family never applies one). E = [R(q) | t; 0 0 0 1], world->camera.
// * Depth range: the z-depths of the image's observed 3D points (z > 0 only), sorted;
//   depth_min = z[int(q_low * n)], depth_max = z[int(q_high * n)] (clamped to n-1), with the
//   original's q_low = 0.01, q_high = 0.99.
// * Depth count (depth_num = 0, the original default): the inverse-depth rule
//   num = (1/dmin - 1/dmax) / (1/dmin - 1/(dmin + dmin/fx)), i.e. one hypothesis per pixel of
//   disparity between the principal point and its right neighbour at dmin (kept fractional, as
//   the original writes it with %f). Fixed count: num = depth_num.
//   Interval = (dmax - dmin) / (num - 1) / interval_scale. The cam's depth line has 4 numbers:
//   min interval num max.
// * View selection: score(i, j) = sum over the 3D points seen by both images of
//   exp(-(theta - theta0)^2 / (2 sigma^2)), theta the triangulation angle in degrees at the point,
//   sigma = sigma1 if theta <= theta0 else sigma2 (5, 1, 10). Each view lists the top
//   `num_sources` other views by descending score (ties: lower index first); the view itself is
//   never listed (the original can list it, with score 0, when fewer than 11 views exist), while
//   other zero-score views are kept, so every list has min(num_sources, N - 1) entries.
// * Images: a .jpg/.jpeg source is copied byte for byte to images/%08d.jpg; any other format is
//   decoded and written losslessly as images/%08d.png (ScanLayout::ImagePath accepts both). Each
//   image's size must equal its camera's width x height.
#pragma once

#include <cstdint>
#include <filesystem>
#include <string>
#include <vector>

#include "m3vs/io/colmap_model.h"
#include "m3vs/io/mvsnet_cam.h"

namespace m3vs::io {

struct ColmapImportOptions {
  // Depth range quantiles of the observed point depths (colmap2mvsnet: 1% / 99%).
  double depth_quantile_low = 0.01;
  double depth_quantile_high = 0.99;
  // Number of depth hypotheses; 0 = inverse-depth rule (per image, fractional).
  int depth_num = 0;
  // Divides the interval (colmap2mvsnet --interval_scale).
  double interval_scale = 1.0;
  // View-selection score parameters (MVSNet paper): degrees, degrees, degrees.
  double theta0 = 5.0;
  double sigma1 = 1.0;
  double sigma2 = 10.0;
  // Sources listed per view in pair.txt.
  int num_sources = 10;
  // Copy/convert the images (false: write cams, pair.txt and image_ids.txt only).
  bool write_images = true;
  // Show a progress bar while writing images.
  bool progress = true;

  void Check() const;
  std::string ToString() const;
};

// The MVSNet-format description of a COLMAP model (no files involved).
struct ColmapConversion {
  std::vector<uint32_t> image_ids;  // image_ids[mvs_index] = COLMAP image id, ascending
  std::vector<std::string> names;   // COLMAP image names, same order
  std::vector<MvsCamera> cameras;   // per view: E, K, depth_min, interval, num, max
  std::vector<int> num_points;      // observed 3D points per view (used for the depth range)
  PairFile pairs;                   // view selection, ref ids 0..N-1
};

// Throws DataError for non-pinhole cameras (naming the camera, its model and
// `colmap image_undistorter`), images with a missing camera, or images without a usable depth
// range (no observed point in front of the camera, or depth_max <= depth_min).
ColmapConversion ConvertColmapModel(const ColmapModel& model, const ColmapImportOptions& options);

// Score of one 3D point for the view pair with centres ci, cj (degrees-based, see above).
double ViewSelectionScore(const Eigen::Vector3d& point,
                          const Eigen::Vector3d& ci,
                          const Eigen::Vector3d& cj,
                          const ColmapImportOptions& options);

struct ColmapImportResult {
  ColmapConversion conversion;
  std::filesystem::path scan_dir;
  int num_views = 0;
};

// Reads the model in `model_dir` (bin or txt, see ReadColmapModel), converts it, and writes the
// scan folder `out_dir`: images/, cams/, pair.txt, image_ids.txt. Every file is written
// atomically. Throws IoError for missing images, DataError for size mismatches.
ColmapImportResult ImportColmap(const std::filesystem::path& model_dir,
                                const std::filesystem::path& images_dir,
                                const std::filesystem::path& out_dir,
                                const ColmapImportOptions& options = {});

}  // namespace m3vs::io
