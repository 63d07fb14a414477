#include "m3vs/pipeline/reconstruct.h"

#include <nlohmann/json.hpp>
#include <opencv2/core.hpp>

#include <cstdio>
#include <limits>
#include <sstream>

#include "m3vs/data/scan_dataset.h"
#include "m3vs/eval/error_cloud.h"
#include "m3vs/fusion/fusion_io.h"
#include "m3vs/io/image.h"
#include "m3vs/io/layout.h"
#include "m3vs/io/mat_file.h"
#include "m3vs/io/ply.h"
#include "m3vs/util/errors.h"
#include "m3vs/util/file_utils.h"
#include "m3vs/util/logging.h"
#include "m3vs/util/system.h"

namespace m3vs::pipeline {
namespace {

namespace fs = std::filesystem;

// The fused cloud seen from a scan camera (nearest point per pixel), so the summary shows it.
cv::Mat RenderCloud(const io::PointCloud& cloud, const io::MvsCamera& cam, cv::Size size) {
  cv::Mat img(size, CV_8UC3, cv::Scalar(24, 24, 24));
  cv::Mat zbuf(size, CV_32FC1, cv::Scalar(std::numeric_limits<float>::infinity()));
  const Eigen::Matrix3d R = cam.cam_from_world.topLeftCorner<3, 3>();
  const Eigen::Vector3d t = cam.cam_from_world.topRightCorner<3, 1>();
  for (size_t i = 0; i < cloud.size(); ++i) {
    const Eigen::Vector3d x = R * cloud.points[i].cast<double>() + t;
    if (x.z() <= 0) continue;
    const Eigen::Vector3d p = cam.K * x;
    const int u = static_cast<int>(std::lround(p.x() / p.z())),
              v = static_cast<int>(std::lround(p.y() / p.z()));
    if (u < 0 || v < 0 || u >= size.width || v >= size.height) continue;
    if (x.z() >= zbuf.at<float>(v, u)) continue;
    zbuf.at<float>(v, u) = static_cast<float>(x.z());
    const auto& c = cloud.colors.empty() ? std::array<uint8_t, 3>{200, 200, 200} : cloud.colors[i];
    img.at<cv::Vec3b>(v, u) = cv::Vec3b(c[0], c[1], c[2]);
  }
  return img;
}

}  // namespace

void ReconstructOptions::Check() const {
  view.Check();
  infer.Check();
  fusion.Check();
}

ReconstructReport Reconstruct(const fs::path& scan,
                              const fs::path& checkpoint,
                              const fs::path& out,
                              const ReconstructOptions& options) {
  options.Check();
  RequireDirectory(scan);
  SetNumThreads(options.threads);
  ReconstructReport report;
  report.scan = scan;
  report.out = out;
  report.checkpoint = checkpoint;

  // 0. Optional adaptation to this scene (no ground truth involved).
  if (options.adapt_steps > 0) {
    train::AdaptOptions a = options.adapt;
    a.steps = options.adapt_steps;
    a.view = options.view;
    a.threads = options.threads;
    if (a.work_dir.empty()) a.work_dir = out / "adapt";
    Timer adapt_timer;
    report.checkpoint = train::AdaptToScan(scan, checkpoint, out / "adapted.ckpt", a).checkpoint;
    report.adapt_seconds = adapt_timer.Seconds();
  }

  // 1. Depth maps.
  data::ScanDatasetOptions d;
  d.scans = {scan};
  d.views = options.view;
  d.views.load_depth_gt = false;
  const data::ScanDataset dataset(d);
  model::M3vsNet net = infer::LoadInferenceModel(report.checkpoint);
  LogInfo("model " + net->options().ToString() + "; " + std::to_string(dataset.size()) + " views");
  const infer::InferSummary inferred = infer::InferDataset(net, dataset, out, options.infer);
  report.views = inferred.views;
  report.infer_seconds = inferred.seconds;

  // 2. Fusion.
  fusion::FusionLoadOptions load;
  load.num_sources = options.fusion.num_sources;
  load.threads = options.threads;
  const fusion::FusionInputs inputs = fusion::LoadFusionInputs(scan, out, load);
  fusion::FusionOptions fo = options.fusion;
  fo.keep_masks = true;
  const fusion::FusionResult fused = fusion::FuseDepthMaps(inputs.views, inputs.pairs, fo);
  report.cloud = out / "cloud.ply";
  io::WritePly(report.cloud, fused.cloud);
  fusion::WriteFusionMasks(out / "masks", fused.masks);
  report.points = static_cast<int64_t>(fused.cloud.size());
  report.fusion_seconds = fused.seconds;
  report.fusion_confidence = fused.confidence_threshold;
  if (!inputs.views.empty()) {
    const auto& v0 = inputs.views.front();
    io::WriteImage(io::DepthsLayout{out}.CloudPreviewPath(),
                   RenderCloud(fused.cloud, v0.camera, v0.image_size));
  }

  // 3. Evaluation against whatever ground truth the scan has.
  Timer eval_timer;
  nlohmann::json metrics;
  const io::ScanLayout layout{scan};
  if (options.evaluate && fs::exists(layout.GtPointsPath()) && !fused.cloud.empty()) {
    const io::PointCloud gt = io::ReadPly(layout.GtPointsPath());
    if (fs::exists(layout.ObsMaskPath()) && fs::exists(layout.PlanePath())) {
      eval::DtuEvalOptions eo;
      eo.keep_errors = true;
      eo.threads = options.threads;
      try {
        report.dtu = eval::EvaluateDtu(fused.cloud.points,
                                       gt.points,
                                       io::ReadObsMask(layout.ObsMaskPath()),
                                       io::ReadPlane(layout.PlanePath()),
                                       eo);
        metrics["dtu"] = eval::ToJson(*report.dtu);
      } catch (const eval::EmptyObsMaskError& e) {
        // A cloud with no point in the ObsMask cannot be scored, but the reconstruction stands:
        // say so and keep the other figures (metrics.json names the cause). Bad ground-truth
        // files stay errors.
        LogWarning(std::string("DTU evaluation skipped: ") + e.what());
        metrics["dtu_error"] = e.what();
      }
      // Where the reconstruction is wrong: fused points coloured by their distance to the GT.
      eval::CloudEvalOptions co;
      co.keep_errors = true;
      co.threads = options.threads;
      const eval::CloudEvalResult errors = eval::EvaluateClouds(fused.cloud.points, gt.points, co);
      eval::WriteErrorCloud(out / "eval" / "cloud_accuracy.ply",
                            errors.pred_evaluated_points,
                            errors.accuracy_errors,
                            2.0,
                            20.0);
    }
    // (A plain cloud-to-cloud score is not reported: the GT cloud covers the objects only,
    // so fused background points would count as errors; the ObsMask handles that.)
  }
  if (options.evaluate && fs::is_directory(scan / "depth_gt")) {
    eval::DepthMetricsOptions mo;
    mo.default_depth_num = options.view.num_depth;
    mo.interval_scale = options.view.interval_scale;
    report.depth = eval::EvaluateDepthFolder(out, scan, out / "eval", mo);
    metrics["depth"] = eval::ToJson(*report.depth);
  }
  if (options.evaluate) {
    if (const auto sparse =
            eval::LoadSparsePoints(scan, options.sparse_points, options.colmap_model)) {
      eval::SparseEvalOptions so;
      so.threads = options.threads;
      so.fusion_masks = out / "masks";
      report.sparse = eval::EvaluateSparse(*sparse, scan, out, &fused.cloud.points, so);
      metrics["sparse"] = eval::ToJson(*report.sparse);
    }
  }
  report.eval_seconds = eval_timer.Seconds();
  report.peak_rss = PeakRssBytes();
  metrics["views"] = report.views;
  metrics["points"] = report.points;
  metrics["fusion"] = {{"confidence_threshold", report.fusion_confidence},
                       {"options", options.fusion.ToString()}};
  metrics["checkpoint"] = report.checkpoint.string();
  metrics["seconds"] = {{"adapt", report.adapt_seconds},
                        {"infer", report.infer_seconds},
                        {"fusion", report.fusion_seconds},
                        {"eval", report.eval_seconds}};
  metrics["peak_rss_bytes"] = report.peak_rss;
  WriteStreamAtomically(out / "metrics.json",
                        [&](std::ostream& o) { o << metrics.dump(2) << "\n"; });
  return report;
}

std::vector<std::pair<std::string, std::string>> SummaryRows(const ReconstructReport& r) {
  std::vector<std::pair<std::string, std::string>> rows;
  auto row = [&](const std::string& name, const std::string& value) {
    rows.emplace_back(name, value);
  };
  auto num = [](double v, const char* unit) {
    char b[64];
    std::snprintf(b, sizeof(b), "%.3f%s", v, unit);
    return std::string(b);
  };
  row("views", std::to_string(r.views));
  char fused[96];
  std::snprintf(fused,
                sizeof(fused),
                "%lld (confidence > %.3f)",
                static_cast<long long>(r.points),
                r.fusion_confidence);
  row("fused points", fused);
  if (r.adapt_seconds > 0) row("time adapt", num(r.adapt_seconds, " s"));
  row("time infer / fuse / eval",
      num(r.infer_seconds, " s / ") + num(r.fusion_seconds, " s / ") + num(r.eval_seconds, " s"));
  row("peak memory", num(r.peak_rss / double(1 << 30), " GiB"));
  if (r.dtu) {
    row("DTU accuracy (mean)", num(r.dtu->accuracy.mean, " mm"));
    row("DTU completeness (mean)", num(r.dtu->completeness.mean, " mm"));
    row("DTU overall", num(r.dtu->overall, " mm"));
  }
  if (r.depth && !r.depth->thresholds.empty()) {
    row("depth MAE (mean of views)", num(r.depth->mae_mean, ""));
    for (size_t k = 0; k < r.depth->thresholds.size(); ++k) {
      char label[64];
      std::snprintf(label, sizeof(label), "depth within %.0f units", r.depth->thresholds[k]);
      row(label, num(100 * r.depth->within_mean[k], " %"));  // within is a fraction
    }
  }
  if (r.sparse) {
    for (const auto& d : r.sparse->depth) {
      char label[64], value[96];
      std::snprintf(label, sizeof(label), "sparse: coverage, conf > %.2f", d.confidence);
      std::snprintf(value,
                    sizeof(value),
                    "%.1f %%, median rel. error %.3f %%",
                    100 * d.coverage,
                    100 * d.median_rel);
      row(label, value);
    }
    if (r.sparse->fused) {
      char value[96];
      std::snprintf(value,
                    sizeof(value),
                    "%.1f %% kept, median rel. error %.3f %%",
                    100 * r.sparse->fused->coverage,
                    100 * r.sparse->fused->median_rel);
      row("sparse: fused depths", value);
    }
    for (size_t k = 0; k < r.sparse->tau.size(); ++k) {
      char label[64];
      std::snprintf(label,
                    sizeof(label),
                    "sparse within tau %.1f %% (%.4g)",
                    100 * r.sparse->tau[k] / r.sparse->median_depth,
                    r.sparse->tau[k]);
      row(label, num(100 * r.sparse->within_tau[k], " %"));
    }
  }
  row("model", r.checkpoint.string());
  row("point cloud", r.cloud.string());
  return rows;
}

std::string SummaryTable(const ReconstructReport& r) {
  std::ostringstream os;
  os << "m3vs reconstruct: " << r.scan.string() << "\n";
  for (const auto& [name, value] : SummaryRows(r)) {
    char line[200];
    std::snprintf(line, sizeof(line), "  %-34s %s\n", name.c_str(), value.c_str());
    os << line;
  }
  return os.str();
}

}  // namespace m3vs::pipeline
