#include "m3vs/eval/dtu_eval.h"

#include <nlohmann/json.hpp>

#include <cmath>
#include <cstdio>
#include <memory>
#include <sstream>
#include <thread>

#include "m3vs/eval/nearest_neighbor.h"
#include "m3vs/eval/point_sampling.h"
#include "m3vs/util/errors.h"
#include "m3vs/util/system.h"

namespace m3vs::eval {
namespace fs = std::filesystem;

void DtuEvalOptions::Check() const {
  CheckArg(std::isfinite(reduce_spacing), "reduce_spacing must be finite");
  CheckArg(max_dist > 0 && std::isfinite(max_dist), "max_dist must be > 0");
  CheckArg(patch_size >= 0 && std::isfinite(patch_size), "patch_size must be >= 0");
}

std::string DtuEvalOptions::ToString() const {
  std::ostringstream s;
  s << "DtuEvalOptions(reduce_spacing=" << reduce_spacing << ", seed=" << seed
    << ", max_dist=" << max_dist << ", patch_size=" << patch_size << ", threads=" << threads << ")";
  return s.str();
}

DtuResult EvaluateDtu(const std::vector<Eigen::Vector3f>& pred,
                      const std::vector<Eigen::Vector3f>& stl,
                      const io::ObsMask& obs_mask,
                      const Eigen::Vector4d& plane,
                      const DtuEvalOptions& options) {
  options.Check();
  Timer timer;
  const auto& dims = obs_mask.dims;
  if (dims[0] <= 0 || dims[1] <= 0 || dims[2] <= 0 ||
      static_cast<int64_t>(obs_mask.mask.size()) != dims[0] * dims[1] * dims[2])
    throw DataError("ObsMask: the mask has " + std::to_string(obs_mask.mask.size()) +
                    " voxels but its dims are " + std::to_string(dims[0]) + "x" +
                    std::to_string(dims[1]) + "x" + std::to_string(dims[2]));
  if (!(obs_mask.resolution > 0) || !obs_mask.bb_min.allFinite() || !obs_mask.bb_max.allFinite() ||
      (obs_mask.bb_max.array() < obs_mask.bb_min.array()).any())
    throw DataError("ObsMask: invalid bounding box or resolution");
  if (!plane.allFinite() || plane.head<3>().norm() == 0)
    throw DataError("Plane: the plane vector must be finite with a non-zero normal");

  DtuResult r;
  r.pred_points = static_cast<int64_t>(pred.size());
  r.stl_points = static_cast<int64_t>(stl.size());
  std::vector<Eigen::Vector3f> data = FinitePoints(pred);
  const std::vector<Eigen::Vector3f> gt = FinitePoints(stl);
  if (data.empty()) throw DataError("the reconstruction has no (finite) points");
  if (gt.empty()) throw DataError("the STL ground truth has no (finite) points");
  if (options.reduce_spacing > 0) {
    const std::vector<int64_t> kept =
        ReducePoints(data, options.reduce_spacing, options.seed, options.threads);
    std::vector<Eigen::Vector3f> reduced(kept.size());
    for (size_t i = 0; i < kept.size(); ++i) reduced[i] = data[kept[i]];
    data.swap(reduced);
  }
  r.reduced_points = static_cast<int64_t>(data.size());

  // data_in and data_in_mask.
  const Eigen::Vector3d lo = obs_mask.bb_min.array() - options.patch_size;
  const Eigen::Vector3d hi = obs_mask.bb_max.array() + 2.0 * options.patch_size;
  std::vector<Eigen::Vector3f> data_in;
  std::vector<int64_t> in_index;    // index into `data` of each data_in point
  std::vector<int64_t> mask_index;  // indices into data_in
  data_in.reserve(data.size());
  for (size_t i = 0; i < data.size(); ++i) {
    const Eigen::Vector3d p = data[i].cast<double>();
    if ((p.array() < lo.array()).any() || (p.array() >= hi.array()).any()) continue;
    const Eigen::Vector3d v = (p - obs_mask.bb_min) / obs_mask.resolution;
    const int64_t x = static_cast<int64_t>(std::round(v.x()));
    const int64_t y = static_cast<int64_t>(std::round(v.y()));
    const int64_t z = static_cast<int64_t>(std::round(v.z()));
    const bool inside = x >= 0 && y >= 0 && z >= 0 && x < dims[0] && y < dims[1] && z < dims[2];
    if (inside && obs_mask.mask[x + dims[0] * (y + dims[1] * z)])
      mask_index.push_back(static_cast<int64_t>(data_in.size()));
    in_index.push_back(static_cast<int64_t>(i));
    data_in.push_back(data[i]);
  }
  r.data_in = static_cast<int64_t>(data_in.size());
  r.data_in_mask = static_cast<int64_t>(mask_index.size());
  std::vector<int64_t> above;
  for (size_t i = 0; i < gt.size(); ++i) {
    const Eigen::Vector3d p = gt[i].cast<double>();
    if (plane.head<3>().dot(p) + plane[3] > 0) above.push_back(static_cast<int64_t>(i));
  }
  r.stl_above_plane = static_cast<int64_t>(above.size());
  if (mask_index.empty())
    throw EmptyObsMaskError("no reconstructed point falls into the ObsMask: wrong scan or frame?");
  if (above.empty()) throw DataError("no STL point lies above the plane: wrong Plane file?");

  std::unique_ptr<PointKdTree> stl_tree, data_tree;
  {
    std::thread build([&] { stl_tree = std::make_unique<PointKdTree>(&gt); });
    data_tree = std::make_unique<PointKdTree>(&data_in);
    build.join();
  }
  const std::vector<float> acc = NearestDistances(*stl_tree, data_in, &mask_index, options.threads);
  const std::vector<float> comp = NearestDistances(*data_tree, gt, &above, options.threads);
  r.accuracy = ComputeDistanceStats(acc, options.max_dist);
  r.completeness = ComputeDistanceStats(comp, options.max_dist);
  r.overall = 0.5 * (r.accuracy.mean + r.completeness.mean);
  if (options.keep_errors) {
    r.accuracy_errors.assign(data.size(), std::numeric_limits<float>::quiet_NaN());
    for (size_t k = 0; k < mask_index.size(); ++k)
      r.accuracy_errors[in_index[mask_index[k]]] = acc[k];
    r.completeness_errors.assign(gt.size(), std::numeric_limits<float>::quiet_NaN());
    for (size_t k = 0; k < above.size(); ++k) r.completeness_errors[above[k]] = comp[k];
    r.reduced = std::move(data);
  }
  r.seconds = timer.Seconds();
  return r;
}

DtuPaths DtuScanPaths(const fs::path& dtu_dir, int scan) {
  char stl[64], mask[64], plane[64];
  std::snprintf(stl, sizeof(stl), "stl%03d_total.ply", scan);
  std::snprintf(mask, sizeof(mask), "ObsMask%d_10.mat", scan);
  std::snprintf(plane, sizeof(plane), "Plane%d.mat", scan);
  return {
      dtu_dir / "Points" / "stl" / stl, dtu_dir / "ObsMask" / mask, dtu_dir / "ObsMask" / plane};
}

fs::path DtuReconstructionPath(const fs::path& dir, const std::string& method, int scan) {
  char name[64];
  std::snprintf(name, sizeof(name), "%03d_l3.ply", scan);
  return dir / (method + name);
}

std::vector<fs::path> DtuReconstructionCandidates(const fs::path& dir,
                                                  const std::string& method,
                                                  int scan) {
  char padded[32];
  std::snprintf(padded, sizeof(padded), "scan%03d", scan);
  const std::string plain = "scan" + std::to_string(scan);
  std::vector<fs::path> out = {
      DtuReconstructionPath(dir, method, scan), dir / plain / "cloud.ply", dir / (plain + ".ply")};
  if (plain != padded) {  // scans >= 100 have one name
    out.push_back(dir / padded / "cloud.ply");
    out.push_back(dir / (std::string(padded) + ".ply"));
  }
  return out;
}

fs::path FindDtuReconstruction(const fs::path& dir, const std::string& method, int scan) {
  const std::vector<fs::path> candidates = DtuReconstructionCandidates(dir, method, scan);
  std::error_code ec;
  for (const fs::path& p : candidates) {
    if (fs::is_regular_file(p, ec)) return p;
  }
  std::string tried;
  for (const fs::path& p : candidates) tried += "\n  " + p.string();
  throw DataError("no reconstruction of scan " + std::to_string(scan) + " in " + dir.string() +
                  "; tried:" + tried);
}

DtuSummary SummarizeDtu(const std::vector<DtuResult>& results) {
  DtuSummary s;
  for (const DtuResult& r : results) {
    s.accuracy += r.accuracy.mean;
    s.completeness += r.completeness.mean;
  }
  s.scans = static_cast<int>(results.size());
  if (s.scans > 0) {
    s.accuracy /= s.scans;
    s.completeness /= s.scans;
  }
  s.overall = 0.5 * (s.accuracy + s.completeness);
  return s;
}

nlohmann::json ToJson(const DtuResult& r) {
  nlohmann::json j = {{"accuracy", ToJson(r.accuracy)},
                      {"completeness", ToJson(r.completeness)},
                      {"overall", r.overall},
                      {"pred_points", r.pred_points},
                      {"reduced_points", r.reduced_points},
                      {"data_in", r.data_in},
                      {"data_in_mask", r.data_in_mask},
                      {"stl_points", r.stl_points},
                      {"stl_above_plane", r.stl_above_plane},
                      {"seconds", r.seconds}};
  if (r.scan >= 0) j["scan"] = r.scan;
  return j;
}

nlohmann::json ToJson(const DtuSummary& s) {
  return {{"mean_accuracy", s.accuracy},
          {"mean_completeness", s.completeness},
          {"overall", s.overall},
          {"scans", s.scans}};
}

}  // namespace m3vs::eval
