// The DTU point-cloud protocol (docs/fusion-and-evaluation.md; MATLAB BaseEvalMain_web.m /
// PointCompareMain.m / ComputeStat_web.m, as re-implemented by DTUeval-python):
//   1. reduce the reconstruction to `reduce_spacing` (0.2 mm) with the greedy random-order radius
//      pass (ReducePoints; seeded, so reproducible);
//   2. data_in = reduced points inside [BB_min - patch, BB_max + 2 patch) (DTUeval-python's
//      stand-in for MaxDistCP's 60 mm cubes);
//   3. data_in_mask = data_in points whose voxel round((p - BB_min) / Res) (0-based, MATLAB's
//      round half away from zero) is inside the ObsMask grid and set;
//   4. accuracy = NN distances data_in_mask -> STL, completeness = NN distances STL points above
//      the plane (P' [x; 1] > 0) -> data_in; distances >= max_dist (20 mm) are discarded, not
//      clamped; acc / comp = the means of the rest, overall = (acc + comp) / 2.
// MaxDistCP: MATLAB searches, per 60 mm cube, the "to" points inside the cube grown by 60 mm and
// gives 60 to points outside BB. Because every kept distance is < 20 mm < 60 mm, the exact
// nearest neighbour used here agrees with it for all kept distances, except for STL points
// outside BB (MATLAB: 60, discarded; here: their true distance) and in-mask data points up to
// Res/2 outside BB; both are negligible (DTUeval-python: 0.015% on the overall score).
#pragma once

#include <nlohmann/json_fwd.hpp>

#include <Eigen/Core>
#include <cstdint>
#include <filesystem>
#include <string>
#include <vector>

#include "m3vs/eval/cloud_eval.h"
#include "m3vs/io/mat_file.h"
#include "m3vs/util/errors.h"

namespace m3vs::eval {

struct DtuEvalOptions {
  double reduce_spacing = 0.2;  // mm; <= 0 skips the reduction (input already reduced)
  uint64_t seed = 0;            // random order of the reduction
  double max_dist = 20.0;       // mm; distances >= max_dist are discarded
  double patch_size = 60.0;     // mm; data_in bounds [BB_min - patch, BB_max + 2 patch)
  bool keep_errors = false;     // keep per-point distances for error clouds
  int threads = 0;              // <= 0: every core

  void Check() const;
  std::string ToString() const;
};

// No reconstructed point falls into the ObsMask: a property of the reconstruction (for instance
// an untrained model's), not of the ground-truth files, so callers may skip the score.
class EmptyObsMaskError : public DataError {
 public:
  using DataError::DataError;
};

struct DtuResult {
  int scan = -1;               // -1 when unknown
  DistanceStats accuracy;      // data_in_mask -> STL
  DistanceStats completeness;  // STL above plane -> data_in
  double overall = 0.0;        // (accuracy.mean + completeness.mean) / 2
  int64_t pred_points = 0, reduced_points = 0, data_in = 0, data_in_mask = 0;
  int64_t stl_points = 0, stl_above_plane = 0;
  double seconds = 0.0;
  // keep_errors: the reduced points with their accuracy distance (NaN where not evaluated), and
  // one completeness distance per STL point (NaN below the plane).
  std::vector<Eigen::Vector3f> reduced;
  std::vector<float> accuracy_errors;
  std::vector<float> completeness_errors;
};

// Throws DataError for empty clouds, an inconsistent ObsMask, a zero plane, or when no
// reconstructed point falls into the ObsMask / no STL point lies above the plane (the mask does
// not belong to this scan or frame). InvalidArgument for bad options.
DtuResult EvaluateDtu(const std::vector<Eigen::Vector3f>& pred,
                      const std::vector<Eigen::Vector3f>& stl,
                      const io::ObsMask& obs_mask,
                      const Eigen::Vector4d& plane,
                      const DtuEvalOptions& options);

// The DTU "MVS Data" layout: Points/stl/stl%03d_total.ply, ObsMask/ObsMask%d_10.mat,
// ObsMask/Plane%d.mat; and reconstructions named <method>%03d_l3.ply.
struct DtuPaths {
  std::filesystem::path stl, obs_mask, plane;
};
DtuPaths DtuScanPaths(const std::filesystem::path& dtu_dir, int scan);
std::filesystem::path DtuReconstructionPath(const std::filesystem::path& dir,
                                            const std::string& method,
                                            int scan);

// The files a batch evaluation (eval-dtu --pred-dir DIR) accepts for scan N, in the order they
// are tried: DIR/<method>%03d_l3.ply (the DTU convention), then what m3vs writes:
// DIR/scanN/cloud.ply (m3vs reconstruct --out DIR/scanN), DIR/scanN.ply (m3vs fuse --out), and
// the same with a zero-padded scan%03d name.
std::vector<std::filesystem::path> DtuReconstructionCandidates(const std::filesystem::path& dir,
                                                               const std::string& method,
                                                               int scan);
// The first existing file of DtuReconstructionCandidates; DataError listing every name tried
// when there is none.
std::filesystem::path FindDtuReconstruction(const std::filesystem::path& dir,
                                            const std::string& method,
                                            int scan);

// Mean over scans of the per-scan means (the DTU leaderboard numbers).
struct DtuSummary {
  double accuracy = 0.0, completeness = 0.0, overall = 0.0;
  int scans = 0;
};
DtuSummary SummarizeDtu(const std::vector<DtuResult>& results);

nlohmann::json ToJson(const DtuResult& result);
nlohmann::json ToJson(const DtuSummary& summary);

}  // namespace m3vs::eval
