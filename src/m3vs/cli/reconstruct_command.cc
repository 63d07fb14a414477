// m3vs reconstruct SCAN --checkpoint CK --out DIR: inference, fusion and evaluation.
#include <CLI/CLI.hpp>

#include <cstdio>

#include "m3vs/cli/commands.h"
#include "m3vs/cli/pipeline.h"

namespace m3vs::cli {

int RunReconstructCommand(int argc, char** argv) {
  CLI::App app{"Depth maps, fused point cloud and (where GT exists) its evaluation, in one go."};
  std::string scan, checkpoint, out, precision = "fp32", method = "mvsnet";
  ReconstructOptions o;
  o.infer.depth_output = infer::DepthOutput::kRefined;
  app.add_option("scan", scan, "scan folder: images/, cams/, pair.txt")->required();
  app.add_option("--checkpoint", checkpoint, "m3vs model checkpoint or release state dict")
      ->required()
      ->check(CLI::ExistingFile);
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
  app.add_option("--min-views", o.fusion.min_consistent_views, "consistent sources needed")
      ->capture_default_str();
  app.add_option("--threads", o.threads, "CPU threads (0 = every core)");
  app.add_flag(
      "--no-eval", [&](int64_t) { o.evaluate = false; }, "skip the evaluation");
  CLI11_PARSE(app, argc, argv);
  o.infer.precision = model::ParsePrecision(precision);
  o.fusion.method = fusion::ParseFusionMethod(method);
  const ReconstructReport r = Reconstruct(scan, checkpoint, out, o);
  WriteSummaryPages(r, "m3vs reconstruct", "Scan " + scan + ", checkpoint " + checkpoint + ".");
  std::printf("%s  summary: %s\n", SummaryTable(r).c_str(), (r.out / "summary.html").c_str());
  return 0;
}

}  // namespace m3vs::cli
