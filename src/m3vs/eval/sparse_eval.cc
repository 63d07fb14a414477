#include "m3vs/eval/sparse_eval.h"

#include <nlohmann/json.hpp>
#include <opencv2/core.hpp>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <functional>
#include <limits>
#include <set>
#include <sstream>

#include "m3vs/eval/depth_metrics.h"
#include "m3vs/eval/nearest_neighbor.h"
#include "m3vs/io/colmap_model.h"
#include "m3vs/io/image.h"
#include "m3vs/io/layout.h"
#include "m3vs/io/pfm.h"
#include "m3vs/io/text_tokens.h"
#include "m3vs/util/errors.h"
#include "m3vs/util/file_utils.h"
#include "m3vs/util/logging.h"

namespace m3vs::eval {
namespace {

namespace fs = std::filesystem;

double Median(std::vector<double> v) {
  if (v.empty()) return std::numeric_limits<double>::quiet_NaN();
  const size_t mid = v.size() / 2;
  std::nth_element(v.begin(), v.begin() + mid, v.end());
  if (v.size() % 2 == 1) return v[mid];
  const double hi = v[mid];
  return 0.5 * (hi + *std::max_element(v.begin(), v.begin() + mid));
}

Eigen::Vector3d BackProject(const io::MvsCamera& cam, double u, double v, double z) {
  const Eigen::Vector3d x = cam.K.inverse() * Eigen::Vector3d(u * z, v * z, z);
  const Eigen::Matrix3d R = cam.cam_from_world.topLeftCorner<3, 3>();
  const Eigen::Vector3d t = cam.cam_from_world.topRightCorner<3, 1>();
  return R.transpose() * (x - t);
}

std::string Where(const SparseObservation& o, const std::string& source) {
  return source + (o.line > 0 ? ":" + std::to_string(o.line) : "") + " (view " +
         std::to_string(o.view) + ", pixel " + io::FormatDouble(o.u) + " " + io::FormatDouble(o.v) +
         ")";
}

// The map from view `id`'s image pixels to its depth-map pixels, K_depth K_scan^-1, from the
// depth map's camera in DEPTHS/cams/ (GtPixelMapFromCameras with the scan cam as the "depth" side).
GtPixelMap ImageToDepthMap(const io::DepthsLayout& depths,
                           int id,
                           const io::MvsCamera& scan_camera,
                           const fs::path& scan_camera_path) {
  const fs::path path = depths.CameraPath(id);
  if (!fs::is_regular_file(path)) throw DataError("missing depth-map camera " + path.string());
  const io::MvsCamera depth_camera = io::ReadMvsCamera(path);
  if (!depth_camera.SamePose(scan_camera)) {
    throw DataError(path.string() + ": its extrinsic differs from " + scan_camera_path.string() +
                    " (DEPTHS of another scan?)");
  }
  return GtPixelMapFromCameras(scan_camera.K, depth_camera.K);
}

}  // namespace

std::map<int, io::MvsCamera> ReadScanCams(const fs::path& scan_dir) {
  const io::ScanLayout layout{scan_dir};
  RequireDirectory(scan_dir / "cams");
  std::map<int, io::MvsCamera> cams;
  for (const auto& e : fs::directory_iterator(scan_dir / "cams")) {
    const std::string name = e.path().filename().string();
    const size_t us = name.find("_cam.txt");
    if (us == std::string::npos || us + 8 != name.size()) continue;
    int64_t id = 0;
    if (!io::ParseInt64(name.substr(0, us), &id) || id < 0) continue;
    cams[static_cast<int>(id)] = io::ReadMvsCamera(e.path());
  }
  if (cams.empty()) throw DataError(scan_dir.string() + ": no cams/%08d_cam.txt");
  return cams;
}

std::vector<SparseObservation> ReadSparseObservations(const fs::path& path) {
  const std::string text = ReadFileToString(path);
  std::vector<SparseObservation> out;
  std::istringstream in(text);
  std::string line;
  int number = 0, columns = 0;
  while (std::getline(in, line)) {
    ++number;
    const size_t hash = line.find('#');
    if (hash != std::string::npos) line.resize(hash);
    const auto tokens = io::Tokenize(line);
    if (tokens.empty()) continue;
    const int n = static_cast<int>(tokens.size());
    if (n != 4 && n != 5) {
      throw FormatError(path,
                        number,
                        "expected 'view u v depth' or 'point view u v depth', got " +
                            std::to_string(n) + " fields");
    }
    if (columns == 0) columns = n;
    if (n != columns) {
      throw FormatError(path, number, "mixed 4- and 5-column lines");
    }
    SparseObservation o;
    o.line = number;
    int64_t view = 0, point = -1;
    const int k = n - 4;
    bool ok = (k == 0 || (io::ParseInt64(tokens[0].text, &point) && point >= 0)) &&
              io::ParseInt64(tokens[k].text, &view) && view >= 0 && view < (1 << 30) &&
              io::ParseFiniteDouble(tokens[k + 1].text, &o.u) &&
              io::ParseFiniteDouble(tokens[k + 2].text, &o.v) &&
              io::ParseFiniteDouble(tokens[k + 3].text, &o.depth);
    if (!ok) throw FormatError(path, number, "expected integers and finite numbers");
    if (!(o.depth > 0)) throw FormatError(path, number, "depth must be positive");
    o.view = static_cast<int>(view);
    o.point = point;
    out.push_back(o);
  }
  if (out.empty()) throw FormatError(path, number, "no observations");
  return out;
}

SparsePoints SparseFromFile(const fs::path& path, const std::map<int, io::MvsCamera>& cams) {
  SparsePoints s;
  s.source = path.string();
  s.observations = ReadSparseObservations(path);
  std::map<int64_t, std::pair<Eigen::Vector3d, int>> tracks;
  for (const SparseObservation& o : s.observations) {
    auto it = cams.find(o.view);
    if (it == cams.end()) continue;  // reported by EvaluateSparse
    const Eigen::Vector3d X = BackProject(it->second, o.u, o.v, o.depth);
    if (o.point < 0) {
      s.points.push_back(X.cast<float>());
    } else {
      auto& acc = tracks[o.point];
      if (acc.second == 0) acc.first.setZero();
      acc.first += X;
      ++acc.second;
    }
  }
  for (const auto& [id, acc] : tracks) s.points.push_back((acc.first / acc.second).cast<float>());
  return s;
}

SparsePoints SparseFromColmap(const fs::path& model_dir, const fs::path& scan_dir) {
  const io::ColmapModel model = io::ReadColmapModel(model_dir);
  std::map<uint32_t, int> view_of;  // COLMAP image id -> scan view
  const fs::path ids = scan_dir / "image_ids.txt";
  if (fs::exists(ids)) {
    std::istringstream in(ReadFileToString(ids));
    std::string line;
    int number = 0;
    while (std::getline(in, line)) {
      ++number;
      const auto t = io::Tokenize(line);
      if (t.empty() || t[0].text[0] == '#') continue;
      int64_t index = 0, id = 0;
      if (t.size() < 2 || !io::ParseInt64(t[0].text, &index) || !io::ParseInt64(t[1].text, &id)) {
        throw FormatError(ids, number, "expected 'index image_id name'");
      }
      view_of[static_cast<uint32_t>(id)] = static_cast<int>(index);
    }
  } else {
    int index = 0;
    for (const auto& [id, image] : model.images) view_of[id] = index++;
  }
  SparsePoints s;
  s.source = model_dir.string();
  for (const auto& [pid, point] : model.points3d) {
    bool any = false;
    for (const io::ColmapTrackElement& e : point.track) {
      auto img = model.images.find(e.image_id);
      auto view = view_of.find(e.image_id);
      if (img == model.images.end() || view == view_of.end()) continue;
      if (e.point2d_idx >= img->second.points2d.size()) continue;
      const Eigen::Vector4d x = img->second.CamFromWorld() * point.xyz.homogeneous();
      if (!(x.z() > 0)) continue;
      SparseObservation o;
      o.view = view->second;
      o.u = img->second.points2d[e.point2d_idx].x;
      o.v = img->second.points2d[e.point2d_idx].y;
      o.depth = x.z();
      o.point = static_cast<int64_t>(pid);
      s.observations.push_back(o);
      any = true;
    }
    if (any) s.points.push_back(point.xyz.cast<float>());
  }
  if (s.observations.empty()) {
    throw DataError(model_dir.string() + ": the COLMAP model has no observation of a scan view");
  }
  return s;
}

std::optional<SparsePoints> LoadSparsePoints(const fs::path& scan_dir,
                                             const fs::path& points_file,
                                             const fs::path& colmap_model) {
  if (!colmap_model.empty()) return SparseFromColmap(colmap_model, scan_dir);
  fs::path points = points_file;
  for (const char* name : {"sparse_gt_tracks.txt", "sparse_gt.txt"}) {
    if (points.empty() && fs::exists(scan_dir / name)) points = scan_dir / name;
  }
  if (points.empty()) return std::nullopt;
  return SparseFromFile(points, ReadScanCams(scan_dir));
}

void SparseEvalOptions::Check() const {
  CheckArg(!confidence_thresholds.empty(), "SparseEvalOptions: no confidence threshold");
  for (double t : tau_fractions) CheckArg(t > 0, "SparseEvalOptions: tau fractions must be > 0");
}

std::string SparseEvalOptions::ToString() const {
  std::ostringstream os;
  auto list = [&](const char* name, const std::vector<double>& v) {
    os << name << "=";
    for (size_t i = 0; i < v.size(); ++i) os << (i ? "," : "") << v[i];
    os << " ";
  };
  list("confidence", confidence_thresholds);
  list("percent", percent_thresholds);
  list("intervals", interval_thresholds);
  list("tau", tau_fractions);
  return os.str();
}

SparseEvalResult EvaluateSparse(const SparsePoints& sparse,
                                const fs::path& scan_dir,
                                const fs::path& depth_dir,
                                const std::vector<Eigen::Vector3f>* cloud,
                                const SparseEvalOptions& options) {
  options.Check();
  const std::map<int, io::MvsCamera> cams = ReadScanCams(scan_dir);
  const io::ScanLayout layout{scan_dir};
  SparseEvalResult r;
  r.observations = static_cast<int64_t>(sparse.observations.size());
  r.sparse_points = static_cast<int64_t>(sparse.points.size());
  std::vector<double> depths;
  for (const auto& o : sparse.observations) depths.push_back(o.depth);
  r.median_depth = Median(depths);
  const io::DepthsLayout depth_layout{depth_dir};
  // DEPTHS inside the scan folder itself: its cams/ are the scan's, not the depth maps'.
  std::error_code ec;
  const bool in_scan = !depth_dir.empty() && fs::equivalent(scan_dir, depth_dir, ec);
  const bool use_cameras =
      !depth_dir.empty() && fs::is_directory(depth_layout.CameraDir()) && !in_scan;
  if (!depth_dir.empty() && !use_cameras) {
    LogWarning((in_scan ? depth_dir.string() + " is the scan folder, its cams/ are the scan's"
                        : "no cams/ folder in " + depth_dir.string()) +
               ": each observation's depth pixel is guessed from the image and depth-map sizes");
  }

  // Per view: image size, depth map and confidence (loaded once).
  struct ViewMaps {
    cv::Size image;
    cv::Mat depth, confidence, kept;
    GtPixelMap to_depth;  // image pixel -> depth pixel
  };
  std::map<int, ViewMaps> maps;
  auto note = [&](const SparseObservation& o, const std::string& why) {
    if (r.rejects.first_problem.empty()) r.rejects.first_problem = Where(o, sparse.source) + why;
  };
  struct Sample {
    double rel, intervals, confidence;
    bool kept;
  };
  std::vector<Sample> samples;  // one per evaluated observation; rel < 0: no valid depth
  for (const SparseObservation& o : sparse.observations) {
    auto cam = cams.find(o.view);
    if (cam == cams.end()) {
      ++r.rejects.unknown_view;
      note(o, ": the scan has no such view");
      continue;
    }
    auto it = maps.find(o.view);
    if (it == maps.end()) {
      ViewMaps m;
      m.image = io::ReadImageSize(layout.ImagePath(o.view));
      if (!depth_dir.empty()) {
        const fs::path d = depth_layout.DepthPath(o.view);
        const fs::path c = depth_layout.ConfidencePath(o.view);
        if (fs::exists(d)) m.depth = io::ReadPfm(d);
        if (!m.depth.empty()) {
          m.to_depth =
              use_cameras
                  ? ImageToDepthMap(depth_layout, o.view, cam->second, layout.CameraPath(o.view))
                  : GtPixelMap{static_cast<double>(m.depth.cols) / m.image.width,
                               static_cast<double>(m.depth.rows) / m.image.height,
                               0.0,
                               0.0};
        }
        if (!m.depth.empty() && fs::exists(c)) m.confidence = io::ReadPfm(c);
        if (!m.confidence.empty() && m.confidence.size() != m.depth.size()) {
          throw DataError(c.string() + ": confidence size differs from the depth map's");
        }
        if (!m.depth.empty() && !options.fusion_masks.empty()) {
          const fs::path k = options.fusion_masks / (io::ViewFileStem(o.view) + "_final.png");
          if (fs::exists(k)) m.kept = io::ReadImage(k, io::ImageColor::kGray);
          if (!m.kept.empty() && m.kept.size() != m.depth.size()) {
            throw DataError(k.string() + ": mask size differs from the depth map's");
          }
        }
      }
      it = maps.emplace(o.view, std::move(m)).first;
    }
    const ViewMaps& m = it->second;
    if (!(o.u >= -0.5 && o.v >= -0.5 && o.u < m.image.width - 0.5 && o.v < m.image.height - 0.5)) {
      ++r.rejects.outside_image;
      note(o,
           ": outside the " + std::to_string(m.image.width) + "x" + std::to_string(m.image.height) +
               " image");
      continue;
    }
    if (depth_dir.empty()) continue;
    if (m.depth.empty()) {
      ++r.rejects.no_depth_map;
      continue;
    }
    // Up to half a depth pixel beyond the map's edge counts as on it (a whole-image map at 1/4
    // ends 3/8 of its pixel short of the image border); farther is a part that the dataset's
    // crop cut away.
    const double xd = m.to_depth.sx * o.u + m.to_depth.ox;
    const double yd = m.to_depth.sy * o.v + m.to_depth.oy;
    if (use_cameras && !(xd >= -1 && yd >= -1 && xd <= m.depth.cols && yd <= m.depth.rows)) {
      ++r.rejects.outside_depth_map;
      note(o,
           ": outside the " + std::to_string(m.depth.cols) + "x" + std::to_string(m.depth.rows) +
               " depth map");
      continue;
    }
    ++r.evaluated;
    const int x = std::clamp(static_cast<int>(std::lround(xd)), 0, m.depth.cols - 1);
    const int y = std::clamp(static_cast<int>(std::lround(yd)), 0, m.depth.rows - 1);
    const double d = m.depth.at<float>(y, x);
    const double conf = m.confidence.empty() ? 1.0 : m.confidence.at<float>(y, x);
    Sample s{-1, -1, conf, !m.kept.empty() && m.kept.at<uint8_t>(y, x) > 0};
    if (std::isfinite(d) && d > 0) {
      s.rel = std::abs(d - o.depth) / o.depth;
      const double interval = cam->second.depth_interval;
      s.intervals = interval > 0 ? std::abs(d - o.depth) / interval : -1;
    }
    samples.push_back(s);
  }
  if (r.rejects.unknown_view + r.rejects.outside_image + r.rejects.outside_depth_map > 0) {
    LogWarning(std::to_string(r.rejects.unknown_view) + " observations of unknown views, " +
               std::to_string(r.rejects.outside_image) + " outside their image and " +
               std::to_string(r.rejects.outside_depth_map) +
               " outside their depth map were not scored; first: " + r.rejects.first_problem);
  }
  // One row over the samples that `pass` selects.
  auto make_row = [&](double label, const std::function<bool(const Sample&)>& pass) {
    SparseDepthRow row;
    row.confidence = label;
    std::vector<double> rel, intervals;
    for (const Sample& s : samples) {
      if (s.rel < 0 || !pass(s)) continue;
      rel.push_back(s.rel);
      intervals.push_back(s.intervals);
    }
    row.covered = static_cast<int64_t>(rel.size());
    row.coverage = r.evaluated ? static_cast<double>(row.covered) / r.evaluated : 0.0;
    row.median_rel = Median(rel);
    for (double p : options.percent_thresholds) {
      const auto n = std::count_if(rel.begin(), rel.end(), [&](double e) { return e <= p / 100; });
      row.within_pct.push_back(rel.empty() ? 0.0 : static_cast<double>(n) / rel.size());
    }
    for (double k : options.interval_thresholds) {
      const auto n = std::count_if(
          intervals.begin(), intervals.end(), [&](double e) { return e >= 0 && e <= k; });
      row.within_int.push_back(rel.empty() ? 0.0 : static_cast<double>(n) / rel.size());
    }
    return row;
  };
  if (!depth_dir.empty()) {
    for (double t : options.confidence_thresholds) {
      r.depth.push_back(make_row(
          t, [t](const Sample& s) { return s.confidence > t || (t <= 0 && s.confidence >= 0); }));
    }
    if (!options.fusion_masks.empty()) {
      r.fused = make_row(-1, [](const Sample& s) { return s.kept; });
    }
  }
  if (cloud) {
    r.cloud_points = static_cast<int64_t>(cloud->size());
    const PointKdTree tree(cloud);
    const std::vector<float> dist = NearestDistances(tree, sparse.points, nullptr, options.threads);
    for (double f : options.tau_fractions) {
      const double tau = f * r.median_depth;
      const auto n = std::count_if(dist.begin(), dist.end(), [&](float d) { return d <= tau; });
      r.tau.push_back(tau);
      r.within_tau.push_back(dist.empty() ? 0.0 : static_cast<double>(n) / dist.size());
    }
  }
  return r;
}

}  // namespace m3vs::eval
