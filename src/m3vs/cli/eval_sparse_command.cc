// m3vs eval-sparse DEPTHS SCAN [--points FILE | --colmap MODEL] [--cloud PLY] [--json OUT]:
// depth maps (and a fused cloud) scored against sparse points (eval/sparse_eval.h).
#include <CLI/CLI.hpp>
#include <nlohmann/json.hpp>

#include <cstdio>
#include <filesystem>
#include <string>

#include "m3vs/cli/commands.h"
#include "m3vs/cli/flags.h"
#include "m3vs/eval/sparse_eval.h"
#include "m3vs/io/layout.h"
#include "m3vs/io/mvsnet_cam.h"
#include "m3vs/io/ply.h"
#include "m3vs/util/errors.h"
#include "m3vs/util/file_utils.h"

namespace m3vs::cli {

namespace fs = std::filesystem;

int RunEvalSparseCommand(int argc, char** argv) {
  CLI::App app =
      MakeApp("eval-sparse",
              "Depth maps and fused clouds scored against sparse points: a sparse_gt.txt (view u v "
              "depth) or a COLMAP model's points and observations.",
              "recon data/real/herz-jesus-p8 --points data/real/herz-jesus-p8/sparse_gt_tracks.txt "
              "--cloud recon/cloud.ply --json sparse.json");
  std::string depths, scan, points, colmap, cloud, json;
  eval::SparseEvalOptions o;
  app.add_option("DEPTHS", depths, "folder with depth_est/ (and confidence/, cams/); '-' for none")
      ->required();
  app.add_option("SCAN", scan, "scan folder: cams/, images/")->required();
  auto* p = app.add_option("--points",
                           points,
                           "sparse_gt.txt or sparse_gt_tracks.txt (default: the scan's own, "
                           "tracks first)");
  app.add_option("--colmap", colmap, "COLMAP model folder (text or binary)")->excludes(p);
  app.add_option("--cloud", cloud, "fused point cloud (PLY) to score");
  app.add_option("--json", json, "write the figures as JSON");
  std::string masks;
  app.add_option("--masks", masks, "fusion masks (fuse --masks DIR): score the kept depths too");
  app.add_option("--confidence", o.confidence_thresholds, "confidence thresholds (> t)")
      ->capture_default_str();
  app.add_option("--tau",
                 o.tau_fractions,
                 "cloud distance thresholds, fractions of the median "
                 "depth")
      ->capture_default_str();
  AddThreadsFlag(app, &o.threads);
  if (const int code = Parse(app, argc, argv); code >= 0) return code;
  RequireDirectory(scan);
  if (!masks.empty()) {
    RequireDirectory(masks);
    o.fusion_masks = masks;
  }
  const std::optional<eval::SparsePoints> sparse = eval::LoadSparsePoints(scan, points, colmap);
  if (!sparse) {
    throw InvalidArgument(scan +
                          " has no sparse_gt_tracks.txt or sparse_gt.txt: give --points "
                          "FILE or --colmap MODEL");
  }
  io::PointCloud pc;
  if (!cloud.empty()) pc = io::ReadPly(cloud);
  const eval::SparseEvalResult r =
      eval::EvaluateSparse(*sparse,
                           scan,
                           depths == "-" ? fs::path() : fs::path(depths),
                           cloud.empty() ? nullptr : &pc.points,
                           o);
  std::printf("%s", eval::SparseTable(r).c_str());
  if (!json.empty()) {
    WriteStreamAtomically(json, [&](std::ostream& out) { out << eval::ToJson(r).dump(2) << "\n"; });
  }
  return 0;
}

}  // namespace m3vs::cli
