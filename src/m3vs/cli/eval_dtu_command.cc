// m3vs eval-dtu: the DTU point-cloud protocol (accuracy, completeness, overall in mm), for one
// scan (--pred/--gt/--obsmask/--plane) or a batch over scans (--pred-dir/--dtu/--scans).
#include <CLI/CLI.hpp>
#include <nlohmann/json.hpp>

#include <cstdio>
#include <string>
#include <vector>

#include "m3vs/cli/commands.h"
#include "m3vs/cli/flags.h"
#include "m3vs/eval/dtu_eval.h"
#include "m3vs/eval/error_cloud.h"
#include "m3vs/io/mat_file.h"
#include "m3vs/io/ply.h"
#include "m3vs/util/errors.h"
#include "m3vs/util/file_utils.h"

namespace m3vs::cli {
namespace {

eval::DtuResult EvaluateOne(const std::string& pred,
                            const std::string& gt,
                            const std::string& obsmask,
                            const std::string& plane,
                            int scan,
                            const eval::DtuEvalOptions& o) {
  const io::PointCloud p = io::ReadPly(pred);
  const io::PointCloud g = io::ReadPly(gt);
  eval::DtuResult r =
      eval::EvaluateDtu(p.points, g.points, io::ReadObsMask(obsmask), io::ReadPlane(plane), o);
  r.scan = scan;
  const std::string label = scan >= 0 ? "scan " + std::to_string(scan) : pred;
  std::printf("%s: acc %.4f  comp %.4f  overall %.4f mm  (%lld -> %lld points, %.1fs)\n",
              label.c_str(),
              r.accuracy.mean,
              r.completeness.mean,
              r.overall,
              static_cast<long long>(r.pred_points),
              static_cast<long long>(r.reduced_points),
              r.seconds);
  return r;
}

}  // namespace

int RunEvalDtuCommand(int argc, char** argv) {
  CLI::App app = MakeApp(
      "eval-dtu",
      "DTU evaluation (0.2 mm reduction, ObsMask, Plane, 20 mm outlier cut). One scan: --pred "
      "--gt --obsmask --plane. Batch: --pred-dir --dtu --scans (files <prefix>%03d_l3.ply, or what "
      "m3vs writes: scanN/cloud.ply, scanN.ply; "
      "DTU 'MVS Data' layout Points/stl/stl%03d_total.ply, ObsMask/ObsMask%d_10.mat, "
      "ObsMask/Plane%d.mat).",
      "--pred recon/cloud.ply --gt scan1/gt/points.ply --obsmask scan1/gt/ObsMask.mat --plane "
      "scan1/gt/Plane.mat");
  std::string pred, gt, obsmask, plane, out, error_cloud, pred_dir, dtu, prefix = "mvsnet";
  std::vector<int> scans;
  int scan = -1;
  eval::DtuEvalOptions o;
  app.add_option("--pred", pred, "reconstruction PLY (mm, DTU frame)");
  app.add_option("--gt", gt, "STL points PLY (stl%03d_total.ply)");
  app.add_option("--obsmask", obsmask, "ObsMask%d_10.mat");
  app.add_option("--plane", plane, "Plane%d.mat");
  app.add_option("--scan", scan, "scan number (reported only)");
  app.add_option(
      "--pred-dir", pred_dir, "batch: folder of <prefix>%03d_l3.ply, scanN/cloud.ply or scanN.ply");
  app.add_option("--dtu", dtu, "batch: DTU 'MVS Data' folder");
  app.add_option("--scans", scans, "batch: scan numbers")->delimiter(',');
  app.add_option("--prefix", prefix, "batch: DTU file name prefix (<prefix>%03d_l3.ply)")
      ->capture_default_str();
  app.add_option("--json", out, "write the results as JSON");
  app.add_option("--error-cloud",
                 error_cloud,
                 "write <stem>_acc.ply and <stem>_comp.ply coloured by distance (single scan)");
  app.add_option("--spacing", o.reduce_spacing, "reduction spacing in mm (<= 0: none)")
      ->capture_default_str();
  app.add_option("--max-dist", o.max_dist, "discard distances >= this (mm)")->capture_default_str();
  app.add_option("--patch", o.patch_size, "data bounds [BB_min - p, BB_max + 2p)")
      ->capture_default_str();
  app.add_option("--seed", o.seed, "random order of the reduction")->capture_default_str();
  AddThreadsFlag(app, &o.threads);
  if (const int code = Parse(app, argc, argv); code >= 0) return code;
  const bool single = !pred.empty() || !gt.empty() || !obsmask.empty() || !plane.empty();
  const bool batch = !pred_dir.empty() || !dtu.empty() || !scans.empty();
  if (single == batch)
    throw InvalidArgument("give either --pred --gt --obsmask --plane, or --pred-dir --dtu --scans");
  o.keep_errors = !error_cloud.empty();
  o.Check();
  nlohmann::json j;
  if (single) {
    if (pred.empty() || gt.empty() || obsmask.empty() || plane.empty())
      throw InvalidArgument("a single-scan evaluation needs --pred, --gt, --obsmask and --plane");
    const eval::DtuResult r = EvaluateOne(pred, gt, obsmask, plane, scan, o);
    if (!error_cloud.empty()) {
      const io::PointCloud g = io::ReadPly(gt);
      eval::WriteErrorCloud(
          eval::WithSuffix(error_cloud, "_acc"), r.reduced, r.accuracy_errors, 10.0, o.max_dist);
      eval::WriteErrorCloud(eval::WithSuffix(error_cloud, "_comp"),
                            eval::FinitePoints(g.points),
                            r.completeness_errors,
                            10.0,
                            o.max_dist);
    }
    j = eval::ToJson(r);
  } else {
    if (pred_dir.empty() || dtu.empty() || scans.empty())
      throw InvalidArgument("a batch evaluation needs --pred-dir, --dtu and --scans");
    if (!error_cloud.empty()) throw InvalidArgument("--error-cloud is for a single scan");
    std::vector<eval::DtuResult> results;
    for (const int s : scans) {
      const eval::DtuPaths paths = eval::DtuScanPaths(dtu, s);
      results.push_back(EvaluateOne(eval::FindDtuReconstruction(pred_dir, prefix, s).string(),
                                    paths.stl.string(),
                                    paths.obs_mask.string(),
                                    paths.plane.string(),
                                    s,
                                    o));
    }
    const eval::DtuSummary summary = eval::SummarizeDtu(results);
    std::printf("mean over %d scans: acc %.4f  comp %.4f  overall %.4f mm\n",
                summary.scans,
                summary.accuracy,
                summary.completeness,
                summary.overall);
    j["summary"] = eval::ToJson(summary);
    j["scans"] = nlohmann::json::array();
    for (const auto& r : results) j["scans"].push_back(eval::ToJson(r));
  }
  if (!out.empty()) {
    const std::string text = j.dump(2) + "\n";
    WriteStreamAtomically(out, [&](std::ostream& s) { s << text; });
  }
  return 0;
}

}  // namespace m3vs::cli
