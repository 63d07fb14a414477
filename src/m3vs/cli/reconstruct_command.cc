// m3vs reconstruct SCAN --checkpoint CK --out DIR: inference, fusion and evaluation.
#include <CLI/CLI.hpp>

#include <cstdio>

#include "m3vs/train/trainer.h"

#include "m3vs/cli/commands.h"
#include "m3vs/pipeline/default_model.h"
#include "m3vs/pipeline/reconstruct.h"
#include "m3vs/pipeline/summary_page.h"

namespace m3vs::cli {

int RunReconstructCommand(int argc, char** argv) {
  CLI::App app(
      "Depth maps, fused point cloud and (where GT or sparse points exist) its evaluation, in "
      "one go; optionally adapted to the scan first.\n"
      "Example: m3vs reconstruct data/herz-jesus-p8 --out recon --adapt-steps 100",
      "m3vs reconstruct");
  std::string scan, checkpoint = pipeline::DefaultModel().string(), out, precision = "fp32",
                    method = "mvsnet", points, colmap;
  pipeline::ReconstructOptions o;
  o.infer.depth_output = infer::DepthOutput::kRefined;
  app.add_option("scan", scan, "scan folder: images/, cams/, pair.txt")->required();
  app.add_option("--checkpoint", checkpoint, "m3vs model checkpoint or release state dict")
      ->capture_default_str()
      ->check(CLI::ExistingFile);
  app.add_option("--adapt-steps", o.adapt_steps, "self-supervised steps on this scan first (m3vs adapt)")
      ->capture_default_str();
  app.add_option("--points", points, "sparse points to score against (default: the scan's)");
  app.add_option("--colmap", colmap, "score against a COLMAP model's points instead");
  app.add_option("--out", out, "output folder")->required();
  app.add_option("--views", o.views, "V at inference")->capture_default_str();
  app.add_option("--num-depth", o.num_depth, "D")->capture_default_str();
  app.add_option("--interval-scale", o.interval_scale, "scale of the cams' interval")
      ->capture_default_str();
  app.add_option("--bottom-crop", o.bottom_crop, "rows cut from the bottom (DTU test: 16)");
  app.add_option("--max-width", o.max_width, "downscale to at most this width");
  app.add_option("--max-height", o.max_height, "... and this height");
  app.add_option("--device", o.infer.device, "cpu, cuda or cuda:N")->capture_default_str();
  app.add_option(
         "--precision", precision, "fp32, bf16 or fp16 (CUDA only): the 3-D U-Net's precision")
      ->capture_default_str();
  app.add_option("--tile", o.infer.tile_size, "cost-volume tile (1/4-res pixels, 0 = whole)");
  app.add_option("--fusion", method, "mvsnet or dypcd")->capture_default_str();
  app.add_option("--confidence", o.fusion.confidence_threshold, "photometric threshold")
      ->capture_default_str();
  app.add_option("--conf-quantile",
                 o.fusion.confidence_quantile,
                 "per-scene rule: threshold = min(--confidence, this quantile); 0 = off")
      ->capture_default_str();
  app.add_option("--min-views", o.fusion.min_consistent_views, "consistent sources needed")
      ->capture_default_str();
  app.add_option("--threads", o.threads, "CPU threads (0 = every core)");
  app.add_flag(
      "--no-eval", [&](int64_t) { o.evaluate = false; }, "skip the evaluation");
  CLI11_PARSE(app, argc, argv);
  o.infer.precision = model::ParsePrecision(precision);
  o.fusion.method = fusion::ParseFusionMethod(method);
  o.sparse_points = points;
  o.colmap_model = colmap;
  train::Trainer::InstallSignalHandlers();  // Ctrl-C during adaptation keeps what was learnt
  const pipeline::ReconstructReport r = Reconstruct(scan, checkpoint, out, o);
  pipeline::WriteSummaryPages(r, "m3vs reconstruct", "Scan " + scan + ", model " + r.checkpoint.string() + ".");
  std::printf("%s  summary: %s\n", pipeline::SummaryTable(r).c_str(), (r.out / "summary.html").c_str());
  return 0;
}

}  // namespace m3vs::cli
