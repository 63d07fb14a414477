// m3vs eval-tnt: Tanks and Temples precision / recall / F-score at tau (crop, given alignment,
// voxel downsampling at tau / 2). The toolbox's registration is not run: --align is required.
#include <CLI/CLI.hpp>
#include <nlohmann/json.hpp>

#include <cstdio>
#include <string>

#include "m3vs/cli/commands.h"
#include "m3vs/cli/flags.h"
#include "m3vs/eval/error_cloud.h"
#include "m3vs/eval/tnt_eval.h"
#include "m3vs/io/ply.h"
#include "m3vs/util/file_utils.h"

namespace m3vs::cli {

int RunEvalTntCommand(int argc, char** argv) {
  CLI::App app = MakeApp(
      "eval-tnt",
      "Tanks and Temples F-score: the reconstruction is transformed by --align (4x4, e.g. "
      "<Scene>_trans.txt for a reconstruction in the reference COLMAP frame), cropped by --crop "
      "(<Scene>.json), both clouds voxel-downsampled at tau/2; precision/recall use d < tau.",
      "--pred Barn.ply --gt Barn/Barn.ply --crop Barn/Barn.json --align Barn/Barn_trans.txt --tau "
      "0.01");
  std::string pred, gt, crop, align, out, error_cloud;
  eval::TntEvalOptions o;
  bool no_downsample = false;
  app.add_option("--pred", pred, "reconstruction PLY")->required();
  app.add_option("--gt", gt, "ground-truth PLY (<Scene>.ply)")->required();
  app.add_option("--crop", crop, "SelectionPolygonVolume JSON (<Scene>.json)")->required();
  app.add_option("--align", align, "4x4 alignment (reconstruction -> GT frame)")->required();
  app.add_option("--tau", o.tau, "distance threshold in scene units")->capture_default_str();
  app.add_flag("--no-downsample", no_downsample, "skip the tau/2 voxel downsampling");
  app.add_option("--json", out, "write the result as JSON");
  app.add_option("--error-cloud",
                 error_cloud,
                 "write <stem>_precision.ply and <stem>_recall.ply coloured by distance");
  AddThreadsFlag(app, &o.threads);
  if (const int code = Parse(app, argc, argv); code >= 0) return code;
  o.downsample = !no_downsample;
  o.keep_errors = !error_cloud.empty();
  o.Check();
  const eval::TntResult r = eval::EvaluateTnt(io::ReadPly(pred).points,
                                              io::ReadPly(gt).points,
                                              eval::ReadCropVolume(crop),
                                              eval::ReadMatrix4(align),
                                              o);
  std::printf("tau %g: precision %.2f%%  recall %.2f%%  F-score %.2f  (%lld / %lld points)\n",
              o.tau,
              100 * r.score.precision,
              100 * r.score.recall,
              100 * r.score.fscore,
              static_cast<long long>(r.pred_evaluated),
              static_cast<long long>(r.gt_evaluated));
  if (!error_cloud.empty()) {
    eval::WriteErrorCloud(eval::WithSuffix(error_cloud, "_precision"),
                          r.pred_evaluated_points,
                          r.precision_errors,
                          o.tau,
                          3 * o.tau);
    eval::WriteErrorCloud(eval::WithSuffix(error_cloud, "_recall"),
                          r.gt_evaluated_points,
                          r.recall_errors,
                          o.tau,
                          3 * o.tau);
  }
  if (!out.empty()) {
    const std::string text = eval::ToJson(r).dump(2) + "\n";
    WriteStreamAtomically(out, [&](std::ostream& s) { s << text; });
  }
  return 0;
}

}  // namespace m3vs::cli
