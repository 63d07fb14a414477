// m3vs infer SCAN --checkpoint CK --out DIR [options]
#include <CLI/CLI.hpp>

#include <cstdio>
#include <memory>

#include "m3vs/cli/commands.h"
#include "m3vs/pipeline/default_model.h"
#include "m3vs/data/scan_dataset.h"
#include "m3vs/infer/depth_inference.h"
#include "m3vs/io/layout.h"
#include "m3vs/util/errors.h"
#include "m3vs/util/logging.h"
#include "m3vs/util/system.h"

namespace m3vs::cli {

int RunInferCommand(int argc, char** argv) {
  CLI::App app{"Depth, confidence and normal maps for a scan folder (or a folder of scans)."};
  std::string scan, checkpoint = pipeline::DefaultModel().string(), out, depth_output = "initial",
                    precision = "fp32";
  std::string feature_net = "release";
  infer::InferOptions o;
  data::ScanDatasetOptions d;
  int threads = 0;
  bool no_previews = false, no_normals = false, quiet = false;
  app.add_option("scan", scan, "scan folder (cams/, images/, pair.txt) or a folder of scans")
      ->required();
  app.add_option("--checkpoint",
                 checkpoint,
                 "m3vs model/training checkpoint, or a release state dict "
                 "(tools/export_release_state_dict.py); default: the shipped model")
      ->capture_default_str()
      ->check(CLI::ExistingFile);
  app.add_option("--out", out, "output folder (DEPTHS layout; per scan for a collection)")
      ->required();
  app.add_option("--views", d.views.num_views, "views per sample, reference included")
      ->capture_default_str();
  app.add_option("--depths", d.views.num_depths, "depth hypotheses D (multiple of 8)")
      ->capture_default_str();
  app.add_option("--interval-scale", d.views.interval_scale, "scale of the cam depth interval")
      ->capture_default_str();
  app.add_option("--bottom-crop",
                 d.views.resolution.bottom_crop,
                 "rows cut from the bottom first (DTU test: 16, 1200 -> 1184)")
      ->capture_default_str();
  app.add_option("--max-width", d.views.resolution.max_width, "downscale to at most this width");
  app.add_option("--max-height", d.views.resolution.max_height, "... and this height");
  app.add_option("--device", o.device, "cpu, cuda or cuda:N")->capture_default_str();
  app.add_option(
         "--precision", precision, "fp32, bf16 or fp16 (CUDA only): the 3-D U-Net's precision")
      ->capture_default_str();
  app.add_option("--tile", o.tile_size, "cost-volume tile side in 1/4-res pixels (0 = whole)")
      ->capture_default_str();
  app.add_option("--depth-chunk", o.depth_chunk, "depth planes warped per step")
      ->capture_default_str();
  app.add_option("--depth", depth_output, "depth_est content: initial or refined")
      ->capture_default_str();
  app.add_option("--feature-net",
                 feature_net,
                 "release, paper or plain (only for release state dicts, which do not record it)")
      ->capture_default_str();
  app.add_option("--threads", threads, "CPU threads (0 = every core)");
  app.add_flag("--no-previews", no_previews, "skip the preview PNGs");
  app.add_flag("--no-normals", no_normals, "skip normal/");
  app.add_flag("--quiet", quiet, "no progress bar");
  CLI11_PARSE(app, argc, argv);

  SetNumThreads(threads);
  o.precision = model::ParsePrecision(precision);
  if (depth_output == "initial") {
    o.depth_output = infer::DepthOutput::kInitial;
  } else if (depth_output == "refined") {
    o.depth_output = infer::DepthOutput::kRefined;
  } else {
    throw InvalidArgument("--depth must be initial or refined, got '" + depth_output + "'");
  }
  o.write_previews = !no_previews;
  o.write_normals = !no_normals;
  o.show_progress = !quiet;
  o.Check();

  const io::LayoutKind kind = io::DetectLayout(scan);
  if (kind != io::LayoutKind::kScan && kind != io::LayoutKind::kScanCollection) {
    throw DataError(scan + ": not a scan folder nor a folder of scans (m3vs inspect tells why)");
  }
  d.scans = {scan};
  d.views.load_depth_gt = false;
  data::ScanDataset dataset(d);
  model::M3vsNetOptions fallback;
  fallback.feature_net = model::ParseFeatureNetKind(feature_net);
  auto net = infer::LoadInferenceModel(checkpoint, fallback);
  LogInfo("model: " + net->options().ToString() + "; " + o.ToString());
  LogInfo(std::to_string(dataset.size()) + " reference views");
  const auto summary =
      infer::InferDataset(net,
                          dataset,
                          out,
                          o,
                          /*per_scan_folders=*/kind == io::LayoutKind::kScanCollection);
  std::printf("%s\n", summary.ToString().c_str());
  return 0;
}

}  // namespace m3vs::cli
