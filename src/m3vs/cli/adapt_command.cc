// m3vs adapt SCAN --checkpoint CK --out ADAPTED.ckpt [--steps N] [--minutes M]: self-supervised
// fine-tuning on the user's own scene (train/adapt.h).
#include <CLI/CLI.hpp>

#include <cstdio>

#include "m3vs/cli/commands.h"
#include "m3vs/cli/flags.h"
#include "m3vs/pipeline/default_model.h"
#include "m3vs/train/adapt.h"
#include "m3vs/train/trainer.h"

namespace m3vs::cli {

int RunAdaptCommand(int argc, char** argv) {
  CLI::App app = MakeApp(
      "adapt",
      "Self-supervised fine-tuning on one scan: the multi-metric loss over the scan's own views, "
      "no ground truth. Resumable (rerun the same command); Ctrl-C stops after the current "
      "step and keeps what was learnt.",
      "data/real/herz-jesus-p8 --out herz-adapted.ckpt --steps 150");
  std::string scan, checkpoint, out, precision = "auto", work;
  train::AdaptOptions o;
  bool fresh = false;
  app.add_option("SCAN", scan, "scan folder: images/, cams/, pair.txt")->required();
  AddCheckpointFlag(app, &checkpoint, "the model to start from");
  app.add_option("--out", out, "the adapted model")->required();
  app.add_option("--steps", o.steps, "steps in total (0: --minutes only)")->capture_default_str();
  app.add_option("--minutes", o.minutes, "wall-time bound of this run (0: none)")
      ->capture_default_str();
  app.add_option("--views", o.view.num_views, "V: reference + sources")->capture_default_str();
  app.add_option("--num-depth", o.view.num_depth, "D")->capture_default_str();
  app.add_option("--interval-scale", o.view.interval_scale, "scale of the cams' interval")
      ->capture_default_str();
  app.add_option("--crop-width", o.crop_width, "training crop (0: whole images)")
      ->capture_default_str();
  app.add_option("--crop-height", o.crop_height, "training crop")->capture_default_str();
  app.add_option("--lr", o.lr, "Adam learning rate")->capture_default_str();
  app.add_option("--precision", precision, "auto, bf16 or fp32")->capture_default_str();
  app.add_option("--vgg-weights", o.vgg_weights, "VGG16 weights: adds the feature-wise loss");
  app.add_option("--work", work, "checkpoints and metrics (default: OUT.work)");
  app.add_flag("--fresh", fresh, "ignore checkpoints left in the work folder");
  AddThreadsFlag(app, &o.threads);
  if (const int code = Parse(app, argc, argv); code >= 0) return code;
  o.precision = ParseFlag("--precision", precision, model::ParsePrecision);
  o.work_dir = work;
  o.resume = !fresh;
  train::Trainer::InstallSignalHandlers();
  const train::AdaptReport r = train::AdaptToScan(scan, checkpoint, out, o);
  std::printf("adapted %lld steps (%lld in total) in %.1f s; loss %.4f -> %.4f%s\n  model: %s\n",
              static_cast<long long>(r.steps),
              static_cast<long long>(r.total_steps),
              r.seconds,
              r.first_loss,
              r.last_loss,
              r.interrupted ? " (interrupted: rerun to continue)" : "",
              r.checkpoint.c_str());
  return r.interrupted ? 130 : 0;
}

}  // namespace m3vs::cli
