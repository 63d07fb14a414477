// m3vs demo: a synthetic scan, reconstructed with the shipped default model and evaluated against
// its exact ground truth (pipeline/demo.h). No arguments needed.
#include <CLI/CLI.hpp>

#include <cstdio>

#include "m3vs/cli/commands.h"
#include "m3vs/cli/flags.h"
#include "m3vs/pipeline/demo.h"
#include "m3vs/pipeline/reconstruct.h"

namespace m3vs::cli {

int RunDemoCommand(int argc, char** argv) {
  CLI::App app = MakeApp(
      "demo",
      "Generate a synthetic scan, reconstruct it with the synthetic model and evaluate it; with "
      "--real, reconstruct the shipped real scan with the real model and score it against its "
      "sparse points.",
      "--real --out m3vs-demo");
  pipeline::DemoOptions o;
  std::string out = o.out.string(), checkpoint, precision = "auto";
  app.add_option("--out", out, "output folder")->capture_default_str();
  app.add_option("--checkpoint",
                 checkpoint,
                 "model (default: models/m3vs-synthetic.ckpt; with --real the default model)");
  app.add_flag(
      "--real", o.real, "the real scan data/real/herz-jesus-p8 instead of a synthetic one");
  app.add_option("--views", o.synth.rig.num_views, "cameras of the synthetic scan")
      ->capture_default_str();
  app.add_option("--width", o.synth.width, "image width")->capture_default_str();
  app.add_option("--height", o.synth.height, "image height")->capture_default_str();
  app.add_option("--seed", o.synth.seed, "scene seed")->capture_default_str();
  app.add_option("--max-width",
                 o.reconstruct.view.resolution.max_width,
                 "downscale the images for inference (0 = keep)")
      ->capture_default_str();
  app.add_option("--max-height",
                 o.reconstruct.view.resolution.max_height,
                 "downscale the images for inference (0 = keep)")
      ->capture_default_str();
  app.add_option("--precision", precision, "auto, fp32 or bf16: the 3-D U-Net's precision")
      ->capture_default_str();
  if (const int code = Parse(app, argc, argv); code >= 0) return code;
  o.out = out;
  o.checkpoint = checkpoint;
  o.reconstruct.infer.precision = ParseFlag("--precision", precision, model::ParsePrecision);
  const pipeline::DemoReport r = pipeline::RunDemo(o);
  std::printf("%s  total time: %.1f s\n  summary: %s\n",
              pipeline::SummaryTable(r.reconstruction).c_str(),
              r.seconds,
              (r.reconstruction.out / "summary.html").c_str());
  return 0;
}

}  // namespace m3vs::cli
