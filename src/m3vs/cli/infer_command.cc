// m3vs infer SCAN --out DIR [options]: depth, confidence and normal maps with a checkpoint.
#include <CLI/CLI.hpp>

#include <cstdio>

#include "m3vs/cli/commands.h"
#include "m3vs/cli/flags.h"
#include "m3vs/data/scan_dataset.h"
#include "m3vs/infer/depth_inference.h"
#include "m3vs/io/layout.h"
#include "m3vs/util/errors.h"
#include "m3vs/util/logging.h"
#include "m3vs/util/system.h"

namespace m3vs::cli {

int RunInferCommand(int argc, char** argv) {
  CLI::App app = MakeApp("infer",
                         "Depth, confidence and normal maps for a scan folder (or a folder of "
                         "scans), written as depth_est/, confidence/, normal/ and preview/.",
                         "data/scan1 --out depths --num-depth 192");
  std::string scan, checkpoint, out, feature_net = "release";
  infer::InferOptions o;
  InferFlags flags;
  flags.depth = "initial";  // what the release's eval.py writes
  data::ScanDatasetOptions d;
  int threads = 0;
  bool no_previews = false, no_normals = false, no_progress = false;
  app.add_option("SCAN", scan, "scan folder (cams/, images/, pair.txt) or a folder of scans")
      ->required();
  AddCheckpointFlag(app,
                    &checkpoint,
                    "m3vs model/training checkpoint, or a release state dict "
                    "(tools/export_release_state_dict.py)");
  app.add_option("--out", out, "output folder (per scan for a folder of scans)")->required();
  AddViewFlags(app, &d.views);
  AddInferFlags(app, &o, &flags);
  app.add_option("--feature-net",
                 feature_net,
                 "release, paper or plain (only for release state dicts, which do not record it)")
      ->capture_default_str();
  AddThreadsFlag(app, &threads);
  app.add_flag("--no-previews", no_previews, "skip the preview PNGs");
  app.add_flag("--no-normals", no_normals, "skip normal/");
  AddNoProgressFlag(app, &no_progress);
  if (const int code = Parse(app, argc, argv); code >= 0) return code;

  SetNumThreads(threads);
  o.write_previews = !no_previews;
  o.write_normals = !no_normals;
  o.show_progress = !no_progress;
  ApplyInferFlags(flags, &o);
  model::M3vsNetOptions fallback;
  fallback.feature_net = ParseFlag("--feature-net", feature_net, model::ParseFeatureNetKind);

  const io::LayoutKind kind = io::DetectLayout(scan);
  if (kind != io::LayoutKind::kScan && kind != io::LayoutKind::kScanCollection) {
    throw DataError(scan + ": not a scan folder nor a folder of scans (m3vs inspect tells why)");
  }
  d.scans = {scan};
  d.views.load_depth_gt = false;
  data::ScanDataset dataset(d);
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
