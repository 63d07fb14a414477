#include "m3vs/eval/depth_metrics.h"

#include <nlohmann/json.hpp>
#include <opencv2/core.hpp>
#include <opencv2/imgproc.hpp>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <limits>
#include <optional>
#include <sstream>

#include "m3vs/io/image.h"
#include "m3vs/io/layout.h"
#include "m3vs/io/mvsnet_cam.h"
#include "m3vs/io/pfm.h"
#include "m3vs/util/errors.h"
#include "m3vs/util/file_utils.h"
#include "m3vs/util/logging.h"
#include "m3vs/util/metrics.h"

namespace m3vs::eval {
namespace fs = std::filesystem;
namespace {

std::string SizeOf(const cv::Mat& m) {
  return std::to_string(m.cols) + "x" + std::to_string(m.rows);
}

// View `id`'s map from DEPTHS/cams/ to the GT grid: the scan cam's K, scaled per axis to the GT
// when its size differs from the image's.
GtPixelMap MapFromDepthCamera(const io::DepthsLayout& depths,
                              int id,
                              const io::MvsCamera& scan_camera,
                              const io::ScanLayout& scan,
                              const cv::Size& gt_size) {
  const fs::path path = depths.CameraPath(id);
  if (!fs::is_regular_file(path)) throw DataError("missing depth-map camera " + path.string());
  const io::MvsCamera depth_camera = io::ReadMvsCamera(path);
  if (!depth_camera.SamePose(scan_camera))
    throw DataError(path.string() + ": its extrinsic differs from " + scan.CameraPath(id).string() +
                    " (DEPTHS of another scan?)");
  io::MvsCamera gt_camera = scan_camera;
  const fs::path image = scan.ImagePath(id);
  if (fs::is_regular_file(image)) {
    const cv::Size image_size = io::ReadImageSize(image);
    if (image_size != gt_size)
      gt_camera = gt_camera.Scaled(static_cast<double>(gt_size.width) / image_size.width,
                                   static_cast<double>(gt_size.height) / image_size.height);
  }
  return GtPixelMapFromCameras(depth_camera.K, gt_camera.K);
}

}  // namespace

void DepthMetricsOptions::Check() const {
  for (const double t : thresholds) CheckArg(t > 0 && std::isfinite(t), "thresholds must be > 0");
  for (const double t : interval_thresholds)
    CheckArg(t > 0 && std::isfinite(t), "interval thresholds must be > 0");
  CheckArg(std::isfinite(confidence_threshold), "confidence_threshold must be finite");
  CheckArg(default_depth_num >= 3, "default_depth_num must be >= 3");
  CheckArg(interval >= 0 && std::isfinite(interval), "interval must be >= 0");
  CheckArg(interval_scale > 0 && std::isfinite(interval_scale), "interval_scale must be > 0");
  CheckArg(error_map_max >= 0 && std::isfinite(error_map_max), "error_map_max must be >= 0");
}

std::string DepthMetricsOptions::ToString() const {
  std::ostringstream s;
  s << "DepthMetricsOptions(thresholds=[";
  for (size_t i = 0; i < thresholds.size(); ++i) s << (i ? ", " : "") << thresholds[i];
  s << "], interval_thresholds=[";
  for (size_t i = 0; i < interval_thresholds.size(); ++i)
    s << (i ? ", " : "") << interval_thresholds[i];
  s << "], confidence_threshold=" << confidence_threshold << ", range_mask=" << range_mask
    << ", interval_scale=" << interval_scale << ", interval=" << interval << ")";
  return s.str();
}

DepthViewMetrics ComputeDepthViewMetrics(const cv::Mat& est,
                                         const cv::Mat& gt,
                                         const cv::Mat& confidence,
                                         double interval,
                                         double depth_min,
                                         int depth_num,
                                         const DepthMetricsOptions& options,
                                         cv::Mat* abs_error,
                                         const GtPixelMap* gt_map) {
  options.Check();
  if (est.empty() || est.type() != CV_32FC1 || gt.empty() || gt.type() != CV_32FC1)
    throw DataError("depth metrics need non-empty 1-channel float depth maps");
  int f = 1;
  if (!gt_map && gt.size() != est.size()) {
    f = gt.cols / est.cols;
    if (f < 1 || gt.cols != f * est.cols || gt.rows < f * est.rows || gt.rows >= f * (est.rows + 1))
      throw DataError("the ground-truth depth " + SizeOf(gt) + " does not match the estimate " +
                      SizeOf(est) + " (same size or an integer multiple needed)");
  }
  if (!confidence.empty() && (confidence.type() != CV_32FC1 || confidence.size() != est.size()))
    throw DataError("the confidence map " + SizeOf(confidence) + " does not match the estimate " +
                    SizeOf(est));
  const bool use_conf = !confidence.empty() && options.confidence_threshold >= 0;
  const bool has_interval = interval > 0;
  const bool use_range = options.range_mask && has_interval;
  const double range_lo = depth_min + interval, range_hi = depth_min + (depth_num - 2) * interval;
  const float conf_thr = static_cast<float>(options.confidence_threshold);
  DepthViewMetrics m;
  m.interval = has_interval ? interval : 0.0;
  m.within_count.assign(options.thresholds.size(), 0);
  if (has_interval) m.within_interval_count.assign(options.interval_thresholds.size(), 0);
  if (abs_error)
    abs_error->create(est.size(), CV_32FC1),
        abs_error->setTo(std::numeric_limits<float>::quiet_NaN());
  for (int v = 0; v < est.rows; ++v) {
    const float* e_row = est.ptr<float>(v);
    const long gv = gt_map ? std::lround(gt_map->sy * v + gt_map->oy) : v * f;
    if (gv < 0 || gv >= gt.rows) continue;
    const float* g_row = gt.ptr<float>(static_cast<int>(gv));
    for (int u = 0; u < est.cols; ++u) {
      const long gu = gt_map ? std::lround(gt_map->sx * u + gt_map->ox) : u * f;
      if (gu < 0 || gu >= gt.cols) continue;
      const double g = g_row[gu];
      if (!(std::isfinite(g) && g > 0)) continue;
      if (use_range && !(g > range_lo && g < range_hi)) continue;
      if (use_conf && !(confidence.at<float>(v, u) > conf_thr)) continue;
      const double e = std::isfinite(e_row[u]) ? e_row[u] : 0.0;
      const double err = std::fabs(e - g);
      ++m.pixels;
      m.sum_abs_error += err;
      for (size_t k = 0; k < options.thresholds.size(); ++k)
        m.within_count[k] += WithinThreshold(err, options.thresholds[k]);
      if (has_interval)
        for (size_t k = 0; k < options.interval_thresholds.size(); ++k)
          m.within_interval_count[k] +=
              WithinThreshold(err / interval, options.interval_thresholds[k]);
      if (abs_error) abs_error->at<float>(v, u) = static_cast<float>(err);
    }
  }
  const double n = static_cast<double>(m.pixels);
  m.mae = m.pixels ? m.sum_abs_error / n : std::numeric_limits<double>::quiet_NaN();
  for (const int64_t c : m.within_count)
    m.within.push_back(m.pixels ? c / n : std::numeric_limits<double>::quiet_NaN());
  for (const int64_t c : m.within_interval_count)
    m.within_interval.push_back(m.pixels ? c / n : std::numeric_limits<double>::quiet_NaN());
  return m;
}

GtPixelMap GtPixelMapFromCameras(const Eigen::Matrix3d& k_depth, const Eigen::Matrix3d& k_gt) {
  GtPixelMap m;
  m.sx = k_gt(0, 0) / k_depth(0, 0);
  m.sy = k_gt(1, 1) / k_depth(1, 1);
  m.ox = k_gt(0, 2) - m.sx * k_depth(0, 2);
  m.oy = k_gt(1, 2) - m.sy * k_depth(1, 2);
  if (!(m.sx > 0 && m.sy > 0 && std::isfinite(m.sx) && std::isfinite(m.sy) && std::isfinite(m.ox) &&
        std::isfinite(m.oy)))
    throw DataError("the depth map's and the ground truth's cameras need positive focal lengths");
  return m;
}

DepthMetrics SummarizeDepthMetrics(std::vector<DepthViewMetrics> views,
                                   const DepthMetricsOptions& options) {
  DepthMetrics s;
  s.thresholds = options.thresholds;
  s.interval_thresholds = options.interval_thresholds;
  const size_t nt = options.thresholds.size(), ni = options.interval_thresholds.size();
  s.within_mean.assign(nt, 0.0);
  s.within_pooled.assign(nt, 0.0);
  std::vector<int64_t> pooled(nt, 0), pooled_i(ni, 0);
  std::vector<double> mean_i(ni, 0.0);
  int used = 0, used_i = 0;
  int64_t pixels_i = 0;
  double sum_err = 0.0;
  for (const DepthViewMetrics& v : views) {
    if (v.pixels == 0) continue;
    ++used;
    s.mae_mean += v.mae;
    s.pixels += v.pixels;
    sum_err += v.sum_abs_error;
    for (size_t k = 0; k < nt; ++k) {
      s.within_mean[k] += v.within[k];
      pooled[k] += v.within_count[k];
    }
    if (v.within_interval.size() == ni && ni > 0) {
      ++used_i;
      pixels_i += v.pixels;
      for (size_t k = 0; k < ni; ++k) {
        mean_i[k] += v.within_interval[k];
        pooled_i[k] += v.within_interval_count[k];
      }
    }
  }
  const double nan = std::numeric_limits<double>::quiet_NaN();
  s.mae_mean = used ? s.mae_mean / used : nan;
  s.mae_pooled = s.pixels ? sum_err / s.pixels : nan;
  for (size_t k = 0; k < nt; ++k) {
    s.within_mean[k] = used ? s.within_mean[k] / used : nan;
    s.within_pooled[k] = s.pixels ? static_cast<double>(pooled[k]) / s.pixels : nan;
  }
  if (used_i > 0) {
    for (size_t k = 0; k < ni; ++k) {
      s.within_interval_mean.push_back(mean_i[k] / used_i);
      s.within_interval_pooled.push_back(static_cast<double>(pooled_i[k]) / pixels_i);
    }
  }
  s.views = std::move(views);
  return s;
}

cv::Mat ColorizeError(const cv::Mat& abs_error, double max_error) {
  CheckArg(abs_error.type() == CV_32FC1, "ColorizeError needs a CV_32FC1 error map");
  CheckArg(max_error > 0, "ColorizeError: max_error must be > 0");
  cv::Mat scaled(abs_error.size(), CV_8UC1);
  cv::Mat valid(abs_error.size(), CV_8UC1);
  for (int v = 0; v < abs_error.rows; ++v) {
    for (int u = 0; u < abs_error.cols; ++u) {
      const float e = abs_error.at<float>(v, u);
      valid.at<uint8_t>(v, u) = std::isnan(e) ? 0 : 255;
      scaled.at<uint8_t>(v, u) = static_cast<uint8_t>(
          std::lround(255.0 * std::clamp(std::isnan(e) ? 0.0 : e / max_error, 0.0, 1.0)));
    }
  }
  cv::Mat bgr, rgb;
  cv::applyColorMap(scaled, bgr, cv::COLORMAP_JET);
  cv::cvtColor(bgr, rgb, cv::COLOR_BGR2RGB);
  rgb.setTo(cv::Scalar(0, 0, 0), valid == 0);
  return rgb;
}

DepthMetrics EvaluateDepthFolder(const fs::path& depth_dir,
                                 const fs::path& gt,
                                 const fs::path& out_dir,
                                 const DepthMetricsOptions& options) {
  options.Check();
  const io::DepthsLayout depths{depth_dir};
  RequireDirectory(depths.DepthDir());
  RequireDirectory(gt);
  const bool is_scan =
      io::DetectLayout(gt) == io::LayoutKind::kScan || fs::is_directory(gt / "depth_gt");
  const io::ScanLayout scan{gt};
  const std::vector<int> ids = depths.ListViews();
  if (ids.empty()) throw DataError("no depth_est/%08d.pfm files in " + depth_dir.string());
  // DEPTHS inside the scan folder itself: its cams/ are the scan's, not the depth maps'.
  std::error_code ec;
  const bool in_scan = fs::equivalent(gt, depth_dir, ec);
  const bool use_cameras = is_scan && fs::is_directory(depths.CameraDir()) && !in_scan;
  if (is_scan && !use_cameras)
    LogWarning((in_scan ? depth_dir.string() + " is the scan folder, its cams/ are the scan's"
                        : "no cams/ folder in " + depth_dir.string()) +
               ": the ground truth is sampled at the integer multiple of the depth-map size");
  const double max_error =
      options.error_map_max > 0
          ? options.error_map_max
          : (options.thresholds.empty()
                 ? 1.0
                 : *std::max_element(options.thresholds.begin(), options.thresholds.end()));
  std::vector<DepthViewMetrics> views;
  for (const int id : ids) {
    const fs::path gt_path = is_scan ? scan.GtDepthPath(id) : gt / (io::ViewFileStem(id) + ".pfm");
    if (!fs::is_regular_file(gt_path))
      throw DataError("view " + std::to_string(id) + " has no ground-truth depth " +
                      gt_path.string());
    const cv::Mat est = io::ReadPfm(depths.DepthPath(id));
    const cv::Mat gt_depth = io::ReadPfm(gt_path);
    cv::Mat conf;
    if (options.confidence_threshold >= 0) {
      const fs::path p = depths.ConfidencePath(id);
      if (!fs::is_regular_file(p)) throw DataError("missing confidence map " + p.string());
      conf = io::ReadPfm(p);
    }
    double interval = options.interval, depth_min = 0.0;
    int depth_num = options.default_depth_num;
    std::optional<GtPixelMap> gt_map;
    if (is_scan && fs::is_regular_file(scan.CameraPath(id))) {
      const io::MvsCamera cam = io::ReadMvsCamera(scan.CameraPath(id));
      // The hypothesis step of inference, not the raw cam.txt value.
      if (interval <= 0) interval = cam.depth_interval * options.interval_scale;
      depth_min = cam.depth_min;
      if (cam.depth_num) depth_num = static_cast<int>(*cam.depth_num);
      if (use_cameras) gt_map = MapFromDepthCamera(depths, id, cam, scan, gt_depth.size());
    }
    cv::Mat err;
    DepthViewMetrics m = ComputeDepthViewMetrics(est,
                                                 gt_depth,
                                                 conf,
                                                 interval,
                                                 depth_min,
                                                 depth_num,
                                                 options,
                                                 &err,
                                                 gt_map ? &*gt_map : nullptr);
    m.id = id;
    if (options.write_error_maps)
      io::WriteImage(out_dir / "error_maps" / (io::ViewFileStem(id) + ".png"),
                     ColorizeError(err, max_error));
    views.push_back(std::move(m));
  }
  DepthMetrics metrics = SummarizeDepthMetrics(std::move(views), options);
  const std::string text = ToJson(metrics).dump(2) + "\n";
  WriteStreamAtomically(out_dir / "depth_metrics.json", [&](std::ostream& out) { out << text; });
  return metrics;
}

nlohmann::json ToJson(const DepthMetrics& m) {
  auto named = [](const std::vector<double>& keys,
                  const std::vector<double>& values,
                  const std::string& unit) {
    nlohmann::json j = nlohmann::json::object();
    for (size_t k = 0; k < keys.size() && k < values.size(); ++k) {
      std::ostringstream s;
      s << "<=" << keys[k] << unit;
      j[s.str()] = values[k];
    }
    return j;
  };
  nlohmann::json j;
  j["pixels"] = m.pixels;
  j["mean_of_views"] = {
      {"mae", m.mae_mean},
      {"within", named(m.thresholds, m.within_mean, "")},
      {"within_interval", named(m.interval_thresholds, m.within_interval_mean, " interval")}};
  j["pooled"] = {
      {"mae", m.mae_pooled},
      {"within", named(m.thresholds, m.within_pooled, "")},
      {"within_interval", named(m.interval_thresholds, m.within_interval_pooled, " interval")}};
  j["views"] = nlohmann::json::array();
  for (const DepthViewMetrics& v : m.views) {
    j["views"].push_back(
        {{"id", v.id},
         {"pixels", v.pixels},
         {"mae", v.mae},
         {"interval", v.interval},
         {"within", named(m.thresholds, v.within, "")},
         {"within_interval", named(m.interval_thresholds, v.within_interval, " interval")}});
  }
  return j;
}

}  // namespace m3vs::eval
