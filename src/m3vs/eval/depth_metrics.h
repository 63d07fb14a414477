// Depth-map metrics (docs/fusion-and-evaluation.md). Per view, over the pixels with a valid ground
// truth (finite, > 0; optionally inside the M3VSNet depth range and with confidence > a
// threshold):
//   mae          = mean |d_est - d_gt|                     (scene units, mm for DTU)
//   within[t]    = fraction with |d_est - d_gt| <= t        (thresholds, default 2, 4, 8 units;
//                  = 1 - MVSNet_pytorch's thres<t>mm_error)
//   within_interval[t] = fraction with |d_est - d_gt| / interval <= t   (MVSNet TF "< 1", "< 3";
//                  only when the depth interval is known; interval = cam interval *
//                  interval_scale, the hypothesis step inference used)
// Overall: the mean of the per-view values (MVSNet_pytorch's convention) and the pooled value over
// all pixels of all views. A non-finite estimate counts as depth 0. Depth pixel (u, v) is compared
// with the GT pixel that the cameras map it to (GtPixelMap, from DEPTHS/cams/ and the scan cams);
// without a map (folders without cams/, plain GT folders) the estimate and GT must have the same
// size, or the GT an integer multiple f of it (the GT is then sampled at (f u, f v), the pixel
// that K/f maps depth pixel (u, v) to; extra GT rows/columns from a crop are ignored).
#pragma once

#include <nlohmann/json_fwd.hpp>
#include <opencv2/core/mat.hpp>

#include <Eigen/Core>
#include <cstdint>
#include <filesystem>
#include <string>
#include <vector>

namespace m3vs::eval {

struct DepthMetricsOptions {
  std::vector<double> thresholds = {2.0, 4.0, 8.0};      // scene units, "<="
  std::vector<double> interval_thresholds = {1.0, 3.0};  // depth intervals, "<="
  // Evaluate only pixels with confidence > this (< 0: no confidence mask; M3VSNet logs 0.5).
  double confidence_threshold = -1.0;
  // M3VSNet's range mask: depth_min + interval < gt < depth_min + (depth_num - 2) * interval
  // (needs the cameras' depth range; depth_num defaults to 192 when cam.txt lacks it).
  bool range_mask = false;
  int default_depth_num = 192;
  // The depth interval of the interval metrics and the range mask is the cameras' interval times
  // interval_scale: the scale inference used for its hypotheses (d_k = min + k * interval * s),
  // so "1 interval" means one hypothesis step. The default matches `m3vs infer` and
  // data::ViewOptions (1.06, M3VSNet/MVSNet DTU); 1 gives the raw cam.txt interval.
  double interval_scale = 1.06;
  double interval = 0.0;       // > 0: the (already scaled) interval, used as is for every view
  double error_map_max = 0.0;  // colour scale of the error PNGs; 0 = the largest threshold
  bool write_error_maps = true;

  void Check() const;
  std::string ToString() const;
};

struct DepthViewMetrics {
  int id = 0;
  int64_t pixels = 0;  // evaluated pixels
  double mae = 0.0;
  std::vector<double> within;           // one per threshold
  std::vector<double> within_interval;  // one per interval threshold (empty: no interval)
  double interval = 0.0;                // 0 when unknown
  double sum_abs_error = 0.0;           // for pooling
  std::vector<int64_t> within_count, within_interval_count;
};

// Where estimate pixel (u, v) lies in the GT grid: (round(sx u + ox), round(sy v + oy)).
struct GtPixelMap {
  double sx = 1.0, sy = 1.0, ox = 0.0, oy = 0.0;
};
// The map K_gt * K_depth^-1 of two cameras of the same view (the depth map's, the GT grid's);
// skew is ignored. Throws DataError for non-positive or non-finite focal lengths.
GtPixelMap GtPixelMapFromCameras(const Eigen::Matrix3d& k_depth, const Eigen::Matrix3d& k_gt);

// One view. `interval` is the interval the metrics use (already scaled); `confidence` may be
// empty; `interval` <= 0 disables the interval metrics and the
// range mask. *abs_error (optional) receives (H, W) CV_32FC1 |err|, NaN where not evaluated.
// `gt_map` (optional) places each estimate pixel in the GT (pixels it maps outside the GT are not
// evaluated); without it the sizes must match as described above.
// Throws DataError for mismatched sizes / types.
DepthViewMetrics ComputeDepthViewMetrics(const cv::Mat& estimate,
                                         const cv::Mat& ground_truth,
                                         const cv::Mat& confidence,
                                         double interval,
                                         double depth_min,
                                         int depth_num,
                                         const DepthMetricsOptions& options,
                                         cv::Mat* abs_error = nullptr,
                                         const GtPixelMap* gt_map = nullptr);

struct DepthMetrics {
  std::vector<double> thresholds, interval_thresholds;
  std::vector<DepthViewMetrics> views;
  // Mean of per-view values (views with no evaluated pixel are skipped).
  double mae_mean = 0.0;
  std::vector<double> within_mean, within_interval_mean;
  // Pooled over all evaluated pixels.
  int64_t pixels = 0;
  double mae_pooled = 0.0;
  std::vector<double> within_pooled, within_interval_pooled;
};
DepthMetrics SummarizeDepthMetrics(std::vector<DepthViewMetrics> views,
                                   const DepthMetricsOptions& options);

// |err| -> RGB CV_8UC3 (OpenCV's jet colour map from 0 to max_error, black = not evaluated).
cv::Mat ColorizeError(const cv::Mat& abs_error, double max_error);

// Evaluates DEPTHS/depth_est/%08d.pfm (io::DepthsLayout: every file there; confidence/%08d.pfm
// when the option asks for it) against `gt` = a scan folder (depth_gt/%08d.pfm, intervals from
// cams/) or a plain folder of %08d.pfm. Against a scan, DEPTHS/cams/%08d_cam.txt (the depth map's
// camera) and the scan cam (for the GT grid: K scaled by GT size / image size when they differ)
// give each view's GtPixelMap; DEPTHS without cams/ gets one warning and the size rule. The
// interval of view i is options.interval if > 0, else its cam.txt interval
// times options.interval_scale (a plain GT folder has no cams: no interval metrics). Writes
// <out_dir>/depth_metrics.json and, if enabled, <out_dir>/error_maps/%08d.png. Throws DataError for
// missing GT views.
DepthMetrics EvaluateDepthFolder(const std::filesystem::path& depth_dir,
                                 const std::filesystem::path& gt,
                                 const std::filesystem::path& out_dir,
                                 const DepthMetricsOptions& options);

nlohmann::json ToJson(const DepthMetrics& metrics);

}  // namespace m3vs::eval
