// m3vs demo: a synthetic scan, reconstructed with the shipped default model and evaluated against
// its exact ground truth. No arguments needed.
#include <CLI/CLI.hpp>

#include <cstdio>
#include <cstdlib>

#include "m3vs/cli/commands.h"
#include "m3vs/cli/default_model.h"
#include "m3vs/cli/pipeline.h"
#include "m3vs/synth/synthesize.h"
#include "m3vs/util/errors.h"
#include "m3vs/util/file_utils.h"
#include "m3vs/util/logging.h"
#include "m3vs/util/system.h"

namespace m3vs::cli {
namespace {

namespace fs = std::filesystem;

// The real scan that ships with the source tree (data/real/README.md).
fs::path RealDemoScan() { return fs::path(M3VS_SOURCE_DIR) / "data" / "real" / "herz-jesus-p8"; }

int RunRealDemo(const std::string& out, std::string checkpoint, const std::string& precision) {
  if (checkpoint.empty()) checkpoint = DefaultModel().string();
  if (!fs::exists(checkpoint)) throw IoError(checkpoint, "the model is missing (--checkpoint)");
  const fs::path scan = RealDemoScan();
  RequireDirectory(scan);
  ReconstructOptions ro;  // D = 192 at the cams' intervals, full 768x512 resolution
  ro.infer.depth_output = infer::DepthOutput::kRefined;
  ro.infer.precision = model::ParsePrecision(precision);
  Timer timer;
  LogInfo("reconstructing the real scan " + scan.string() + " with " + checkpoint);
  const ReconstructReport r = Reconstruct(scan, checkpoint, fs::path(out) / "real", ro);
  WriteSummaryPages(r,
                    "m3vs demo --real",
                    "Strecha Herz-Jesus-P8 (8 real photographs, 768x512, ground-truth cameras; "
                    "CVPR 2008), reconstructed by " + checkpoint +
                        " and scored against its sparse points (SIFT tracks triangulated with "
                        "the GT cameras). No model was trained on this scan.");
  std::printf("%s  total time: %.1f s\n  summary: %s\n",
              SummaryTable(r).c_str(),
              timer.Seconds(),
              (r.out / "summary.html").c_str());
  return 0;
}

}  // namespace

int RunDemoCommand(int argc, char** argv) {
  CLI::App app(
      "Generate a synthetic scan, reconstruct it with the synthetic model and evaluate it; with "
      "--real, reconstruct the shipped real scan with the real model and score it against its "
      "sparse points.\n"
      "Example: m3vs demo --real --out m3vs-demo",
      "m3vs demo");
  std::string out = "m3vs-demo", checkpoint;
  bool real = false;
  synth::SynthOptions so;
  so.layout = synth::SynthLayout::kScan;
  so.width = 640;
  so.height = 512;
  so.rig.num_views = 16;
  so.seed = 7;
  so.max_gt_points = 1500000;
  ReconstructOptions ro;
  // As the shipped model was trained (configs/default-synthetic-unsupervised.json): 48 planes of
  // 10.6 mm.
  ro.num_depth = 48;
  ro.interval_scale = 4.24;
  ro.infer.depth_output = infer::DepthOutput::kRefined;
  ro.fusion.num_sources = 6;
  app.add_option("--out", out, "output folder")->capture_default_str();
  app.add_option("--checkpoint", checkpoint,
                 "model (default: models/m3vs-synthetic.ckpt; with --real the default model)");
  app.add_flag("--real", real, "the real scan data/real/herz-jesus-p8 instead of a synthetic one");
  app.add_option("--views", so.rig.num_views, "cameras of the synthetic scan")
      ->capture_default_str();
  app.add_option("--width", so.width, "image width")->capture_default_str();
  app.add_option("--height", so.height, "image height")->capture_default_str();
  app.add_option("--seed", so.seed, "scene seed")->capture_default_str();
  app.add_option("--max-width", ro.max_width, "downscale the images for inference (0 = keep)")
      ->capture_default_str();
  app.add_option("--max-height", ro.max_height, "downscale the images for inference (0 = keep)")
      ->capture_default_str();
  std::string precision = "fp32";
  app.add_option("--precision", precision, "fp32 or bf16: the 3-D U-Net's precision")
      ->capture_default_str();
  CLI11_PARSE(app, argc, argv);
  if (real) return RunRealDemo(out, checkpoint, precision);
  if (checkpoint.empty()) {
    const char* env = std::getenv("M3VS_MODEL");
    checkpoint = env && *env ? env : ShippedModel("m3vs-synthetic.ckpt").string();
  }
  ro.infer.precision = model::ParsePrecision(precision);
  if (!fs::exists(checkpoint)) {
    throw IoError(checkpoint, "the demo model is missing (set M3VS_MODEL or --checkpoint)");
  }
  Timer timer;
  LogInfo("1/3 rendering a synthetic scan (" + std::to_string(so.rig.num_views) + " views, " +
          std::to_string(so.width) + "x" + std::to_string(so.height) + ")");
  const synth::SynthResult scene = synth::Synthesize(so, fs::path(out) / "data");
  const fs::path scan = scene.scan_roots.at(0);
  LogInfo("2/3 reconstructing with " + checkpoint);
  const ReconstructReport r = Reconstruct(scan, checkpoint, fs::path(out) / "reconstruction", ro);
  LogInfo("3/3 writing the summary");
  WriteSummaryPages(r,
                    "m3vs demo",
                    "A synthetic scan with exact ground truth (m3vs synth, seed " +
                        std::to_string(so.seed) + "), reconstructed by the default model " +
                        checkpoint + " and scored with the DTU protocol against its GT surface.");
  std::printf("%s  total time: %.1f s\n  summary: %s\n",
              SummaryTable(r).c_str(),
              timer.Seconds(),
              (r.out / "summary.html").c_str());
  return 0;
}

}  // namespace m3vs::cli
