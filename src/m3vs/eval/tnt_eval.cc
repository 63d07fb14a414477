#include "m3vs/eval/tnt_eval.h"

#include <nlohmann/json.hpp>

#include <algorithm>
#include <cmath>
#include <sstream>

#include "m3vs/eval/nearest_neighbor.h"
#include "m3vs/eval/point_sampling.h"
#include "m3vs/util/errors.h"
#include "m3vs/util/file_utils.h"
#include "m3vs/util/parallel.h"
#include "m3vs/util/system.h"

namespace m3vs::eval {
namespace fs = std::filesystem;

bool CropVolume::Contains(const Eigen::Vector3d& point) const {
  int u = 0, v = 1;
  const int w = orthogonal_axis;
  if (w == 0) {
    u = 1;
    v = 2;
  } else if (w == 1) {
    u = 0;
    v = 2;
  }
  if (point(w) < axis_min || point(w) > axis_max) return false;
  // Crossings of the polygon edges with the line v = point(v); inside iff an odd number of them
  // lie strictly below point(u) (Open3D: lower_bound over the sorted crossings).
  std::vector<double> nodes;
  const size_t n = polygon.size();
  for (size_t i = 0; i < n; ++i) {
    const size_t j = (i + 1) % n;
    const Eigen::Vector3d& a = polygon[i];
    const Eigen::Vector3d& b = polygon[j];
    if ((a(v) < point(v) && b(v) >= point(v)) || (b(v) < point(v) && a(v) >= point(v)))
      nodes.push_back(a(u) + (point(v) - a(v)) / (b(v) - a(v)) * (b(u) - a(u)));
  }
  std::sort(nodes.begin(), nodes.end());
  const auto below = std::lower_bound(nodes.begin(), nodes.end(), point(u)) - nodes.begin();
  return below % 2 == 1;
}

CropVolume ParseCropVolume(const std::string& text, const fs::path& path) {
  nlohmann::json j;
  try {
    j = nlohmann::json::parse(text);
  } catch (const nlohmann::json::exception& e) {
    throw FormatError(path, 0, std::string("valid JSON (") + e.what() + ")");
  }
  auto require = [&](const char* key) -> const nlohmann::json& {
    if (!j.is_object() || !j.contains(key))
      throw FormatError(path, 0, std::string("a SelectionPolygonVolume with \"") + key + "\"");
    return j.at(key);
  };
  CropVolume c;
  try {
    if (j.is_object() && j.contains("class_name") &&
        j.at("class_name").get<std::string>() != "SelectionPolygonVolume")
      throw FormatError(path, 0, "class_name \"SelectionPolygonVolume\"");
    const std::string axis = require("orthogonal_axis").get<std::string>();
    if (axis == "x" || axis == "X") {
      c.orthogonal_axis = 0;
    } else if (axis == "y" || axis == "Y") {
      c.orthogonal_axis = 1;
    } else if (axis == "z" || axis == "Z") {
      c.orthogonal_axis = 2;
    } else {
      throw FormatError(path, 0, "orthogonal_axis x, y or z (got \"" + axis + "\")");
    }
    c.axis_min = require("axis_min").get<double>();
    c.axis_max = require("axis_max").get<double>();
    for (const auto& p : require("bounding_polygon")) {
      if (!p.is_array() || p.size() != 3)
        throw FormatError(path, 0, "bounding_polygon points of 3 numbers");
      c.polygon.emplace_back(p[0].get<double>(), p[1].get<double>(), p[2].get<double>());
    }
  } catch (const nlohmann::json::exception& e) {
    throw FormatError(
        path, 0, std::string("SelectionPolygonVolume fields of the right type (") + e.what() + ")");
  }
  if (c.polygon.size() < 3) throw FormatError(path, 0, "a bounding_polygon of >= 3 points");
  return c;
}

CropVolume ReadCropVolume(const fs::path& path) {
  return ParseCropVolume(ReadFileToString(path), path);
}

Eigen::Matrix4d ReadMatrix4(const fs::path& path) {
  std::istringstream in(ReadFileToString(path));
  Eigen::Matrix4d m;
  for (int i = 0; i < 16; ++i) {
    std::string token;
    if (!(in >> token)) throw FormatError(path, 0, "16 numbers (a 4x4 matrix)");
    try {
      size_t used = 0;
      m(i / 4, i % 4) = std::stod(token, &used);
      if (used != token.size()) throw std::invalid_argument(token);
    } catch (const std::exception&) {
      throw FormatError(path, 0, "a number, got \"" + token + "\"");
    }
  }
  std::string extra;
  if (in >> extra) throw FormatError(path, 0, "exactly 16 numbers");
  if (!m.allFinite()) throw FormatError(path, 0, "finite numbers");
  return m;
}

void TntEvalOptions::Check() const { CheckArg(tau > 0 && std::isfinite(tau), "tau must be > 0"); }

std::string TntEvalOptions::ToString() const {
  std::ostringstream s;
  s << "TntEvalOptions(tau=" << tau << ", downsample=" << downsample << ", threads=" << threads
    << ")";
  return s.str();
}

TntResult EvaluateTnt(const std::vector<Eigen::Vector3f>& pred,
                      const std::vector<Eigen::Vector3f>& gt,
                      const CropVolume& crop,
                      const Eigen::Matrix4d& gt_from_pred,
                      const TntEvalOptions& options) {
  options.Check();
  Timer timer;
  TntResult r;
  r.pred_points = static_cast<int64_t>(pred.size());
  r.gt_points = static_cast<int64_t>(gt.size());
  if (pred.empty()) throw DataError("the reconstruction is empty");
  if (gt.empty()) throw DataError("the ground truth is empty");
  auto transform_and_crop = [&](const std::vector<Eigen::Vector3f>& in, bool transform) {
    std::vector<uint8_t> keep(in.size());
    std::vector<Eigen::Vector3f> moved(in.size());
    ParallelForDynamic(
        (static_cast<int64_t>(in.size()) + 8191) / 8192, options.threads, [&](int64_t b) {
          const size_t lo = b * 8192, hi = std::min(in.size(), lo + 8192);
          for (size_t i = lo; i < hi; ++i) {
            Eigen::Vector3d p = in[i].cast<double>();
            if (transform)
              p = gt_from_pred.topLeftCorner<3, 3>() * p + gt_from_pred.topRightCorner<3, 1>();
            moved[i] = p.cast<float>();
            keep[i] = p.allFinite() && crop.Contains(p);
          }
        });
    std::vector<Eigen::Vector3f> out;
    for (size_t i = 0; i < in.size(); ++i)
      if (keep[i]) out.push_back(moved[i]);
    return out;
  };
  std::vector<Eigen::Vector3f> p = transform_and_crop(pred, true);
  std::vector<Eigen::Vector3f> g = transform_and_crop(gt, false);
  r.pred_cropped = static_cast<int64_t>(p.size());
  r.gt_cropped = static_cast<int64_t>(g.size());
  if (p.empty()) throw DataError("no reconstruction point lies inside the crop volume");
  if (g.empty()) throw DataError("no ground-truth point lies inside the crop volume");
  if (options.downsample) {
    p = VoxelDownsample(p, options.tau / 2);
    g = VoxelDownsample(g, options.tau / 2);
  }
  r.pred_evaluated = static_cast<int64_t>(p.size());
  r.gt_evaluated = static_cast<int64_t>(g.size());
  auto [d1, d2] = NearestDistancesBothWays(p, g, options.threads);
  r.score = ComputeFScore(d1, d2, options.tau);
  r.precision_distances = ComputeDistanceStats(d1);
  r.recall_distances = ComputeDistanceStats(d2);
  if (options.keep_errors) {
    r.pred_evaluated_points = std::move(p);
    r.gt_evaluated_points = std::move(g);
    r.precision_errors = std::move(d1);
    r.recall_errors = std::move(d2);
  }
  r.seconds = timer.Seconds();
  return r;
}

nlohmann::json ToJson(const TntResult& r) {
  return {{"tau", r.score.tau},
          {"precision", r.score.precision},
          {"recall", r.score.recall},
          {"fscore", r.score.fscore},
          {"pred_points", r.pred_points},
          {"pred_cropped", r.pred_cropped},
          {"pred_evaluated", r.pred_evaluated},
          {"gt_points", r.gt_points},
          {"gt_cropped", r.gt_cropped},
          {"gt_evaluated", r.gt_evaluated},
          {"precision_distances", ToJson(r.precision_distances)},
          {"recall_distances", ToJson(r.recall_distances)},
          {"seconds", r.seconds}};
}

}  // namespace m3vs::eval
