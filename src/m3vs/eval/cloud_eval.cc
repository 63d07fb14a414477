#include "m3vs/eval/cloud_eval.h"

#include <nlohmann/json.hpp>

#include <algorithm>
#include <cmath>
#include <sstream>

#include "m3vs/eval/nearest_neighbor.h"
#include "m3vs/eval/point_sampling.h"
#include "m3vs/util/errors.h"
#include "m3vs/util/system.h"

namespace m3vs::eval {

DistanceStats ComputeDistanceStats(const std::vector<float>& distances, double max_dist) {
  DistanceStats s;
  std::vector<float> used;
  used.reserve(distances.size());
  for (const float d : distances) {
    if (std::isnan(d)) continue;
    ++s.evaluated;
    if (d < max_dist) used.push_back(d);
  }
  s.used = static_cast<int64_t>(used.size());
  if (used.empty()) return s;
  double sum = 0.0;
  for (const float d : used) sum += d;
  s.mean = sum / used.size();
  double var = 0.0;
  for (const float d : used) var += (d - s.mean) * (d - s.mean);
  s.stddev = std::sqrt(var / used.size());
  const size_t mid = used.size() / 2;
  std::nth_element(used.begin(), used.begin() + mid, used.end());
  double median = used[mid];
  if (used.size() % 2 == 0) {
    median = 0.5 * (median + *std::max_element(used.begin(), used.begin() + mid));
  }
  s.median = median;
  return s;
}

FScore ComputeFScore(const std::vector<float>& pred_to_gt,
                     const std::vector<float>& gt_to_pred,
                     double tau) {
  FScore f;
  f.tau = tau;
  int64_t p = 0, r = 0;
  for (const float d : pred_to_gt) p += d < tau;
  for (const float d : gt_to_pred) r += d < tau;
  f.precision = pred_to_gt.empty() ? 0.0 : static_cast<double>(p) / pred_to_gt.size();
  f.recall = gt_to_pred.empty() ? 0.0 : static_cast<double>(r) / gt_to_pred.size();
  f.fscore =
      f.precision + f.recall > 0 ? 2.0 * f.precision * f.recall / (f.precision + f.recall) : 0.0;
  return f;
}

void CloudEvalOptions::Check() const {
  CheckArg(std::isfinite(reduce_spacing), "reduce_spacing must be finite");
  CheckArg(max_dist > 0, "max_dist must be > 0");
  for (const double t : taus) CheckArg(t > 0 && std::isfinite(t), "every tau must be > 0");
}

std::string CloudEvalOptions::ToString() const {
  std::ostringstream s;
  s << "CloudEvalOptions(reduce_spacing=" << reduce_spacing << ", seed=" << seed
    << ", max_dist=" << max_dist << ", taus=[";
  for (size_t i = 0; i < taus.size(); ++i) s << (i ? ", " : "") << taus[i];
  s << "], threads=" << threads << ")";
  return s.str();
}

std::vector<Eigen::Vector3f> FinitePoints(const std::vector<Eigen::Vector3f>& points) {
  std::vector<Eigen::Vector3f> out;
  out.reserve(points.size());
  for (const auto& p : points)
    if (p.allFinite()) out.push_back(p);
  return out;
}

CloudEvalResult EvaluateClouds(const std::vector<Eigen::Vector3f>& pred,
                               const std::vector<Eigen::Vector3f>& gt,
                               const CloudEvalOptions& options) {
  options.Check();
  Timer timer;
  CloudEvalResult r;
  r.pred_points = static_cast<int64_t>(pred.size());
  r.gt_points = static_cast<int64_t>(gt.size());
  std::vector<Eigen::Vector3f> p = FinitePoints(pred);
  const std::vector<Eigen::Vector3f> g = FinitePoints(gt);
  if (p.empty()) throw DataError("the reconstruction has no (finite) points");
  if (g.empty()) throw DataError("the ground truth has no (finite) points");
  if (options.reduce_spacing > 0) {
    const std::vector<int64_t> kept =
        ReducePoints(p, options.reduce_spacing, options.seed, options.threads);
    std::vector<Eigen::Vector3f> reduced(kept.size());
    for (size_t i = 0; i < kept.size(); ++i) reduced[i] = p[kept[i]];
    p.swap(reduced);
  }
  r.pred_evaluated = static_cast<int64_t>(p.size());
  auto [acc, comp] = NearestDistancesBothWays(p, g, options.threads);
  r.accuracy = ComputeDistanceStats(acc, options.max_dist);
  r.completeness = ComputeDistanceStats(comp, options.max_dist);
  r.overall = 0.5 * (r.accuracy.mean + r.completeness.mean);
  for (const double tau : options.taus) r.fscores.push_back(ComputeFScore(acc, comp, tau));
  if (options.keep_errors) {
    r.pred_evaluated_points = std::move(p);
    r.accuracy_errors = std::move(acc);
    r.completeness_errors = std::move(comp);
  }
  r.seconds = timer.Seconds();
  return r;
}

nlohmann::json ToJson(const DistanceStats& s) {
  return {{"mean", s.mean},
          {"median", s.median},
          {"stddev", s.stddev},
          {"used", s.used},
          {"evaluated", s.evaluated}};
}

nlohmann::json ToJson(const FScore& f) {
  return {{"tau", f.tau}, {"precision", f.precision}, {"recall", f.recall}, {"fscore", f.fscore}};
}

nlohmann::json ToJson(const CloudEvalResult& r) {
  nlohmann::json j = {{"accuracy", ToJson(r.accuracy)},
                      {"completeness", ToJson(r.completeness)},
                      {"overall", r.overall},
                      {"pred_points", r.pred_points},
                      {"pred_evaluated", r.pred_evaluated},
                      {"gt_points", r.gt_points},
                      {"seconds", r.seconds}};
  j["fscores"] = nlohmann::json::array();
  for (const FScore& f : r.fscores) j["fscores"].push_back(ToJson(f));
  return j;
}

}  // namespace m3vs::eval
