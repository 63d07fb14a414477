// m3vs reconstruct SCAN --out DIR: inference, fusion and evaluation (pipeline/reconstruct.h).
#include <CLI/CLI.hpp>

#include <cstdio>

#include "m3vs/cli/commands.h"
#include "m3vs/cli/flags.h"
#include "m3vs/pipeline/reconstruct.h"
#include "m3vs/pipeline/summary_page.h"
#include "m3vs/train/trainer.h"

namespace m3vs::cli {

int RunReconstructCommand(int argc, char** argv) {
  CLI::App app = MakeApp("reconstruct",
                         "Depth maps, fused point cloud and (where GT or sparse points exist) its "
                         "evaluation, in one go; optionally adapted to the scan first.",
                         "data/real/herz-jesus-p8 --out recon --adapt-steps 100");
  std::string scan, checkpoint, out, method = "mvsnet", points, colmap;
  pipeline::ReconstructOptions o;
  InferFlags flags;
  app.add_option("SCAN", scan, "scan folder: images/, cams/, pair.txt")->required();
  AddCheckpointFlag(app, &checkpoint, "m3vs model checkpoint or release state dict");
  app.add_option("--out", out, "output folder")->required();
  app.add_option(
         "--adapt-steps", o.adapt_steps, "self-supervised steps on this scan first (m3vs adapt)")
      ->capture_default_str()
      ->check(CLI::NonNegativeNumber);
  app.add_option("--points", points, "sparse points to score against (default: the scan's)");
  app.add_option("--colmap", colmap, "score against a COLMAP model's points instead");
  AddViewFlags(app, &o.view);
  AddInferFlags(app, &o.infer, &flags);
  AddFusionFlags(app, &o.fusion, &method);
  AddThreadsFlag(app, &o.threads);
  app.add_flag(
      "--no-eval", [&](int64_t) { o.evaluate = false; }, "skip the evaluation");
  if (const int code = Parse(app, argc, argv); code >= 0) return code;
  ApplyInferFlags(flags, &o.infer);
  ApplyFusionFlags(method, &o.fusion);
  o.sparse_points = points;
  o.colmap_model = colmap;
  train::Trainer::InstallSignalHandlers();  // Ctrl-C during adaptation keeps what was learnt
  const pipeline::ReconstructReport r = pipeline::Reconstruct(scan, checkpoint, out, o);
  pipeline::WriteSummaryPages(
      r, "m3vs reconstruct", "Scan " + scan + ", model " + r.checkpoint.string() + ".");
  std::printf(
      "%s  summary: %s\n", pipeline::SummaryTable(r).c_str(), (r.out / "summary.html").c_str());
  return 0;
}

}  // namespace m3vs::cli
