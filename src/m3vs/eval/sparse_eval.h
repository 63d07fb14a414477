// Depth maps and fused clouds scored against sparse points, which every COLMAP user has: a
// scan's sparse_gt.txt ("view u v depth" per observation, or "point view u v depth" tracks), or a
// COLMAP model's own points3D and their observations.
//
// Depth maps (DEPTHS/depth_est, DEPTHS/confidence): observation (view, u, v, z) is looked up at
// the depth pixel nearest to K_d K^-1 (u, v, 1), K_d the depth map's camera in DEPTHS/cams/
// (written by m3vs infer after the dataset's resize and crop) and K the scan cam's. Older DEPTHS
// without cams/ get one warning and the guess (u sx, v sy), sx = depth width / image width (and
// sy alike). Observations more than half a depth pixel beyond the depth map (cut away by a crop)
// are counted apart, not evaluated. Per confidence threshold t ("> t"):
//   coverage        = share of the observations (in views with a depth map) whose depth is
//                     valid (> 0, finite) with confidence > t
//   median_rel      = median |d - z| / z over the covered ones
//   within_pct[p]   = share of the covered with |d - z| / z <= p %      (0.5, 1, 2, 5)
//   within_int[k]   = share of the covered with |d - z| <= k intervals (1, 2, 4; the view's
//                     cam DEPTH_INTERVAL)
// Clouds: the share of sparse points with a cloud point within tau = fraction x the median
// observation depth (fractions 0.005 and 0.01).
// Observations outside their image, or of views the scan does not have, are counted and
// reported (with the first offending line), never silently dropped.
#pragma once

#include <nlohmann/json_fwd.hpp>

#include <Eigen/Core>
#include <Eigen/Geometry>
#include <cstdint>
#include <filesystem>
#include <map>
#include <optional>
#include <string>
#include <vector>

#include "m3vs/io/mvsnet_cam.h"

namespace m3vs::eval {

struct SparseObservation {
  int view = 0;
  double u = 0, v = 0;  // pixel of the stored image (the cam's K convention)
  double depth = 0;     // z in the view's camera frame
  int64_t point = -1;   // track id, -1 when the file has none
  int line = 0;         // source line (1-based; 0 for COLMAP models)
};

struct SparsePoints {
  std::string source;  // file or model path
  std::vector<SparseObservation> observations;
  // World points: the tracks' mean back-projections, the COLMAP points, or one per observation
  // when the file has no track ids.
  std::vector<Eigen::Vector3f> points;
};

// "view u v depth" or "point view u v depth" lines ('#' comments and blank lines skipped).
// FormatError with path and line for anything else, or non-positive depths.
std::vector<SparseObservation> ReadSparseObservations(const std::filesystem::path& path);
// The observations of a COLMAP model (text or binary), mapped to scan views through
// SCAN/image_ids.txt ("index image_id name", written by m3vs import-colmap), or ascending image
// id when it is absent. Depth = z of the point in the image's camera.
SparsePoints SparseFromColmap(const std::filesystem::path& model_dir,
                              const std::filesystem::path& scan_dir);
// Every view's cam in SCAN/cams (DataError when there is none).
std::map<int, io::MvsCamera> ReadScanCams(const std::filesystem::path& scan_dir);
// The sparse points of SCAN: `colmap_model` when given, else `points_file`, else the scan's own
// sparse_gt_tracks.txt or sparse_gt.txt. nullopt when none of these exists.
std::optional<SparsePoints> LoadSparsePoints(const std::filesystem::path& scan_dir,
                                             const std::filesystem::path& points_file = {},
                                             const std::filesystem::path& colmap_model = {});
// Fills `points` of a sparse_gt file's observations from the scan's cams.
SparsePoints SparseFromFile(const std::filesystem::path& path,
                            const std::map<int, io::MvsCamera>& cams);

struct SparseEvalOptions {
  std::vector<double> confidence_thresholds = {0.0, 0.5, 0.8};  // "> t"; 0 = every valid depth
  std::vector<double> percent_thresholds = {0.5, 1.0, 2.0, 5.0};
  std::vector<double> interval_thresholds = {1.0, 2.0, 4.0};
  std::vector<double> tau_fractions = {0.005, 0.01};  // of the median depth, for clouds
  // Fusion masks (DIR/%08d_final.png, m3vs fuse --masks, reconstruct's masks/): also score the
  // observations whose depth pixel the fusion kept, i.e. the fused cloud's own depths.
  std::filesystem::path fusion_masks;
  int threads = 0;

  void Check() const;
  std::string ToString() const;
};

struct SparseDepthRow {
  double confidence = 0;  // threshold
  int64_t covered = 0;
  double coverage = 0;                         // covered / evaluated observations
  double median_rel = 0;                       // NaN when nothing is covered
  std::vector<double> within_pct, within_int;  // shares of the covered
};

struct SparseRejects {
  int64_t unknown_view = 0;       // view not in the scan's cams
  int64_t outside_image = 0;      // pixel outside [0, W) x [0, H) of the view's image
  int64_t no_depth_map = 0;       // view has no depth map in DEPTHS
  int64_t outside_depth_map = 0;  // inside the image, but not on its depth map (cropped away)
  std::string first_problem;      // the first rejected observation, with its line
};

struct SparseEvalResult {
  int64_t observations = 0;  // read
  int64_t evaluated = 0;     // in views with a depth map, inside the image and the depth map
  double median_depth = 0;   // of all observations
  SparseRejects rejects;
  std::vector<SparseDepthRow> depth;  // one per confidence threshold (empty without DEPTHS)
  // With fusion_masks: the observations at pixels the fusion kept (confidence = -1; coverage =
  // the kept share of the evaluated observations).
  std::optional<SparseDepthRow> fused;
  // Cloud: points, and per tau fraction the tau and the share of sparse points within it.
  int64_t cloud_points = -1;  // -1: no cloud given
  int64_t sparse_points = 0;
  std::vector<double> tau, within_tau;
};

// Scores DEPTHS (depth_est/, optional confidence/, cams/) of SCAN against `sparse`. An empty
// `depth_dir` skips the depth-map part; a null `cloud` skips the cloud part. DataError when
// DEPTHS has cams/ but not a depth map's camera, or one whose extrinsic differs from the scan's.
SparseEvalResult EvaluateSparse(const SparsePoints& sparse,
                                const std::filesystem::path& scan_dir,
                                const std::filesystem::path& depth_dir,
                                const std::vector<Eigen::Vector3f>* cloud,
                                const SparseEvalOptions& options);

nlohmann::json ToJson(const SparseEvalResult& result);
// A terminal table.
std::string SparseTable(const SparseEvalResult& result);

}  // namespace m3vs::eval
