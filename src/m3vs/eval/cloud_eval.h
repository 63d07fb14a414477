// Point-cloud comparison: accuracy (reconstruction -> ground truth) and completeness (ground
// truth -> reconstruction) as nearest-neighbour distances, plus precision / recall / F-score at
// distance thresholds. The plain mode (`m3vs eval-cloud`) for synthetic scenes, and the shared
// statistics of the DTU and Tanks and Temples protocols.
#pragma once

#include <nlohmann/json_fwd.hpp>

#include <Eigen/Core>
#include <cstdint>
#include <limits>
#include <string>
#include <vector>

namespace m3vs::eval {

// Statistics of the distances d with d < max_dist (the others are discarded, DTU style).
struct DistanceStats {
  int64_t evaluated = 0;  // distances considered
  int64_t used = 0;       // of those, d < max_dist
  double mean = std::numeric_limits<double>::quiet_NaN();
  double median = std::numeric_limits<double>::quiet_NaN();
  double stddev = std::numeric_limits<double>::quiet_NaN();
};
DistanceStats ComputeDistanceStats(const std::vector<float>& distances,
                                   double max_dist = std::numeric_limits<double>::infinity());

// Precision, recall and F-score at one threshold tau (strict "<", Tanks and Temples).
struct FScore {
  double tau = 0.0;
  double precision = 0.0;  // #(d_pred->gt < tau) / |pred|
  double recall = 0.0;     // #(d_gt->pred < tau) / |gt|
  double fscore = 0.0;     // 2PR / (P + R), 0 when P + R = 0
};
FScore ComputeFScore(const std::vector<float>& pred_to_gt,
                     const std::vector<float>& gt_to_pred,
                     double tau);

struct CloudEvalOptions {
  // Greedy radius reduction of the reconstruction before evaluation (<= 0: none).
  double reduce_spacing = 0.0;
  uint64_t seed = 0;  // for the reduction's random order
  // Distances >= max_dist are discarded from accuracy / completeness (inf: keep all).
  double max_dist = std::numeric_limits<double>::infinity();
  std::vector<double> taus;  // thresholds for precision / recall / F-score (may be empty)
  bool keep_errors = false;  // keep the per-point distances (error clouds)
  int threads = 0;           // <= 0: every core

  void Check() const;
  std::string ToString() const;
};

struct CloudEvalResult {
  DistanceStats accuracy;       // pred -> gt
  DistanceStats completeness;   // gt -> pred
  double overall = 0.0;         // (accuracy.mean + completeness.mean) / 2
  std::vector<FScore> fscores;  // one per tau
  int64_t pred_points = 0, pred_evaluated = 0, gt_points = 0;
  double seconds = 0.0;
  // keep_errors: the evaluated reconstruction points and both distance sets.
  std::vector<Eigen::Vector3f> pred_evaluated_points;
  std::vector<float> accuracy_errors, completeness_errors;
};

// Throws DataError for an empty reconstruction or ground truth (after dropping non-finite
// points), InvalidArgument for bad options.
CloudEvalResult EvaluateClouds(const std::vector<Eigen::Vector3f>& pred,
                               const std::vector<Eigen::Vector3f>& gt,
                               const CloudEvalOptions& options);

nlohmann::json ToJson(const DistanceStats& stats);
nlohmann::json ToJson(const FScore& f);
nlohmann::json ToJson(const CloudEvalResult& result);

// The finite points of `points`.
std::vector<Eigen::Vector3f> FinitePoints(const std::vector<Eigen::Vector3f>& points);

}  // namespace m3vs::eval
