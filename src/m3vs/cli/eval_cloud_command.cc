// m3vs eval-cloud: a reconstruction against a GT cloud with no masks (synthetic scenes):
// accuracy, completeness, overall and F-scores.
#include <CLI/CLI.hpp>
#include <nlohmann/json.hpp>

#include <cstdio>
#include <string>

#include "m3vs/cli/commands.h"
#include "m3vs/cli/flags.h"
#include "m3vs/eval/cloud_eval.h"
#include "m3vs/eval/error_cloud.h"
#include "m3vs/io/ply.h"
#include "m3vs/util/file_utils.h"

namespace m3vs::cli {

int RunEvalCloudCommand(int argc, char** argv) {
  CLI::App app = MakeApp(
      "eval-cloud",
      "Compare a reconstruction with a ground-truth cloud (no masks): mean nearest-neighbour "
      "distances both ways and precision/recall/F at each --tau.",
      "--pred recon/cloud.ply --gt data/dtu_testing/scan1/gt/points.ply --tau 1,2");
  std::string pred, gt, out, error_cloud;
  eval::CloudEvalOptions o;
  o.taus = {};
  app.add_option("--pred", pred, "reconstruction PLY")->required();
  app.add_option("--gt", gt, "ground-truth PLY (e.g. scanN/gt/points.ply)")->required();
  app.add_option("--tau", o.taus, "F-score thresholds (repeatable or comma separated)")
      ->delimiter(',');
  app.add_option("--spacing", o.reduce_spacing, "greedy reduction of the reconstruction (0: none)")
      ->capture_default_str();
  app.add_option("--max-dist", o.max_dist, "discard distances >= this from acc/comp")
      ->capture_default_str();
  app.add_option("--seed", o.seed, "random order of the reduction")->capture_default_str();
  app.add_option("--json", out, "write the result as JSON");
  app.add_option("--error-cloud", error_cloud, "write <stem>_acc.ply and <stem>_comp.ply");
  AddThreadsFlag(app, &o.threads);
  if (const int code = Parse(app, argc, argv); code >= 0) return code;
  o.keep_errors = !error_cloud.empty();
  o.Check();
  const io::PointCloud g = io::ReadPly(gt);
  const eval::CloudEvalResult r = eval::EvaluateClouds(io::ReadPly(pred).points, g.points, o);
  std::printf("acc %.6g  comp %.6g  overall %.6g  (%lld / %lld points)\n",
              r.accuracy.mean,
              r.completeness.mean,
              r.overall,
              static_cast<long long>(r.pred_evaluated),
              static_cast<long long>(r.gt_points));
  for (const auto& f : r.fscores)
    std::printf("  tau %g: precision %.2f%%  recall %.2f%%  F %.2f\n",
                f.tau,
                100 * f.precision,
                100 * f.recall,
                100 * f.fscore);
  if (!error_cloud.empty()) {
    const double vis = !o.taus.empty()       ? o.taus.back()
                       : r.accuracy.mean > 0 ? 3 * r.accuracy.mean
                                             : 1.0;
    eval::WriteErrorCloud(eval::WithSuffix(error_cloud, "_acc"),
                          r.pred_evaluated_points,
                          r.accuracy_errors,
                          vis,
                          o.max_dist);
    eval::WriteErrorCloud(eval::WithSuffix(error_cloud, "_comp"),
                          eval::FinitePoints(g.points),
                          r.completeness_errors,
                          vis,
                          o.max_dist);
  }
  if (!out.empty()) {
    const std::string text = eval::ToJson(r).dump(2) + "\n";
    WriteStreamAtomically(out, [&](std::ostream& s) { s << text; });
  }
  return 0;
}

}  // namespace m3vs::cli
