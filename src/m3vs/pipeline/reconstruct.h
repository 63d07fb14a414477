// The main job of m3vs in one call: inference, fusion and, where ground truth exists, evaluation
// (`m3vs reconstruct`). The top layer of the library, so that applications and tests can call
// what the CLI calls.
#pragma once

#include <filesystem>
#include <optional>
#include <string>
#include <utility>
#include <vector>

#include "m3vs/data/dataset.h"
#include "m3vs/eval/cloud_eval.h"
#include "m3vs/eval/depth_metrics.h"
#include "m3vs/eval/dtu_eval.h"
#include "m3vs/eval/sparse_eval.h"
#include "m3vs/fusion/depth_fusion.h"
#include "m3vs/infer/depth_inference.h"
#include "m3vs/train/adapt.h"

namespace m3vs::pipeline {

struct ReconstructOptions {
  // V = 3 (M3VSNet eval), D = 192, the cams' interval x 1.06, resolution; depth GT never loaded.
  data::ViewOptions view;
  infer::InferOptions infer;     // device, precision, tiles; depth_output refined by default
  fusion::FusionOptions fusion;  // MVSNet filter: conf > min(0.8, scene median), < 1 px,
                                 // < 0.01, >= 3 sources
  bool evaluate = true;          // when the scan has gt/ (synthetic scans), depth_gt/ or sparse
                                 // points (sparse_gt_tracks.txt / sparse_gt.txt)
  std::filesystem::path sparse_points;  // sparse points file (default: the scan's own)
  std::filesystem::path colmap_model;   // or a COLMAP model's points (eval-sparse --colmap)
  int threads = 0;
  // Self-supervised adaptation to the scan before inference (0: none): OUT/adapted.ckpt.
  int64_t adapt_steps = 0;
  train::AdaptOptions adapt;

  void Check() const;
};

struct ReconstructReport {
  std::filesystem::path scan, out, cloud;
  int64_t views = 0, points = 0;
  double fusion_confidence = 0;  // the photometric threshold the fusion used
  double adapt_seconds = 0, infer_seconds = 0, fusion_seconds = 0, eval_seconds = 0;
  std::filesystem::path checkpoint;  // the model used (the adapted one after adaptation)
  int64_t peak_rss = 0;
  std::optional<eval::DtuResult> dtu;            // DTU protocol with the scan's ObsMask/Plane
  std::optional<eval::DepthMetrics> depth;       // depth maps vs depth_gt
  std::optional<eval::SparseEvalResult> sparse;  // depth maps and cloud vs sparse points
};

// SCAN -> OUT/{depth_est, confidence, normal, cams, preview}/ (io::DepthsLayout), OUT/cloud.ply,
// OUT/masks/, OUT/eval/ (error clouds, error maps) and OUT/metrics.json. The pages:
// summary_page.h.
ReconstructReport Reconstruct(const std::filesystem::path& scan,
                              const std::filesystem::path& checkpoint,
                              const std::filesystem::path& out,
                              const ReconstructOptions& options);

// The figures as (name, value) rows, in the order of the table: the terminal table and the
// HTML page show the same rows.
std::vector<std::pair<std::string, std::string>> SummaryRows(const ReconstructReport& report);
// The figures as a terminal table.
std::string SummaryTable(const ReconstructReport& report);

}  // namespace m3vs::pipeline
