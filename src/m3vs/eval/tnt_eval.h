// Tanks and Temples scoring (docs/fusion-and-evaluation.md; isl-org/TanksAndTemples
// python_toolbox/evaluation EvaluateHisto): the reconstruction is transformed by the given 4x4
// alignment, cropped with the Open3D SelectionPolygonVolume, voxel-downsampled at tau / 2
// (Open3D semantics); the GT is cropped and downsampled the same way; precision = fraction of
// reconstruction points with NN distance to the GT < tau, recall = fraction of GT points with NN
// distance to the reconstruction < tau (strict), F = 2PR / (P + R).
// The toolbox's registration (RANSAC on camera centres + 3 ICP refinements) is NOT done: the
// alignment must be given (for the training scenes, <Scene>_trans.txt is the alignment of the
// reference COLMAP frame; a reconstruction in another frame needs its own registration first).
#pragma once

#include <nlohmann/json_fwd.hpp>

#include <Eigen/Core>
#include <filesystem>
#include <string>
#include <vector>

#include "m3vs/eval/cloud_eval.h"

namespace m3vs::eval {

// Open3D's SelectionPolygonVolume: a polygon in the plane of two axes, extruded along
// `orthogonal_axis` between axis_min and axis_max (inclusive).
struct CropVolume {
  int orthogonal_axis = 2;  // 0 = x, 1 = y, 2 = z
  double axis_min = 0.0, axis_max = 0.0;
  std::vector<Eigen::Vector3d> polygon;

  // Open3D's CropInPolygon test, exactly (crossing-number with its edge rules).
  bool Contains(const Eigen::Vector3d& p) const;
};

// Parses the JSON (class_name "SelectionPolygonVolume", version 1.0, orthogonal_axis, axis_min,
// axis_max, bounding_polygon). Throws IoError / FormatError.
CropVolume ReadCropVolume(const std::filesystem::path& path);
CropVolume ParseCropVolume(const std::string& text, const std::filesystem::path& path);

// A 4x4 matrix as 16 whitespace-separated numbers (row-major), e.g. <Scene>_trans.txt.
Eigen::Matrix4d ReadMatrix4(const std::filesystem::path& path);

struct TntEvalOptions {
  double tau = 0.01;         // scene units (Barn 0.01, Caterpillar 0.005, Ignatius 0.003, ...)
  bool downsample = true;    // voxel downsample both clouds at tau / 2
  bool keep_errors = false;  // keep the downsampled points and their distances
  int threads = 0;           // <= 0: every core

  void Check() const;
  std::string ToString() const;
};

struct TntResult {
  FScore score;
  int64_t pred_points = 0, pred_cropped = 0, pred_evaluated = 0;
  int64_t gt_points = 0, gt_cropped = 0, gt_evaluated = 0;
  DistanceStats precision_distances, recall_distances;
  double seconds = 0.0;
  // keep_errors:
  std::vector<Eigen::Vector3f> pred_evaluated_points, gt_evaluated_points;
  std::vector<float> precision_errors, recall_errors;
};

// Throws DataError when a cloud is empty or nothing survives the crop.
TntResult EvaluateTnt(const std::vector<Eigen::Vector3f>& pred,
                      const std::vector<Eigen::Vector3f>& gt,
                      const CropVolume& crop,
                      const Eigen::Matrix4d& gt_from_pred,
                      const TntEvalOptions& options);

nlohmann::json ToJson(const TntResult& result);

}  // namespace m3vs::eval
