// m3vs synth --out DIR: synthetic scenes with exact GT in the DTU layouts (m3vs/synth/synthesize.h,
// docs/synthetic-scenes.md).
#include <CLI/CLI.hpp>

#include <cstdio>
#include <map>
#include <string>

#include "m3vs/cli/commands.h"
#include "m3vs/cli/flags.h"
#include "m3vs/synth/synthesize.h"
#include "m3vs/util/logging.h"
#include "m3vs/util/progress.h"

namespace m3vs::cli {

int RunSynthCommand(int argc, char** argv) {
  CLI::App app =
      MakeApp("synth",
              "Render synthetic multi-view scenes (spheres, boxes, cylinders on a table) with "
              "exact GT depth, GT point cloud and DTU evaluation masks, in the DTU training "
              "and/or scan layouts",
              "--out data --layout both --scans 3 --seed 1");
  std::string out_dir;
  synth::SynthOptions o;
  app.add_option("--out",
                 out_dir,
                 "output folder (layout both: OUT/dtu_training and OUT/dtu_testing/scanN)")
      ->required();
  std::string layout = "both";
  app.add_option("--layout",
                 layout,
                 "scan (OUT/scanN), training (the DTU training layout at OUT) or both "
                 "(OUT/dtu_testing/scanN and OUT/dtu_training)")
      ->capture_default_str();
  app.add_option("--scans", o.num_scans, "number of scans")->capture_default_str();
  app.add_option("--first-scan", o.first_scan, "number of the first scan (scanN)")
      ->capture_default_str();
  app.add_option("--views", o.rig.num_views, "cameras per scan")->capture_default_str();
  app.add_option("--width", o.width, "scan-layout image width")->capture_default_str();
  app.add_option("--height", o.height, "scan-layout image height")->capture_default_str();
  app.add_option("--train-width", o.train_width, "training image width (depth: 1/4)")
      ->capture_default_str();
  app.add_option("--train-height", o.train_height, "training image height (depth: 1/4)")
      ->capture_default_str();
  app.add_option("--seed", o.seed, "random seed (scenes, textures, lights)")->capture_default_str();
  app.add_option(
         "--supersampling", o.render.supersampling, "anti-aliasing: s x s samples per pixel")
      ->capture_default_str();
  app.add_option("--specular",
                 o.render.specular,
                 "multiplier of the Blinn-Phong highlights (0 = Lambertian only)")
      ->capture_default_str();
  app.add_option("--scan-light", o.scan_light, "lighting condition (0..6) of the scan images")
      ->capture_default_str();
  app.add_option("--jpeg-quality", o.jpeg_quality, "scan images JPEG quality")
      ->capture_default_str();
  app.add_option("--val-scans", o.val_scans, "scans listed in val.txt (-1 = auto)")
      ->capture_default_str();
  app.add_option("--test-scans", o.test_scans, "scans listed in test.txt (-1 = auto)")
      ->capture_default_str();
  app.add_option("--gt-spacing", o.gt_spacing, "GT point cloud spacing, mm")->capture_default_str();
  app.add_option("--max-gt-points", o.max_gt_points, "cap on GT points per scan")
      ->capture_default_str();
  app.add_option("--min-objects", o.scene.min_objects, "objects per scan, at least")
      ->capture_default_str();
  app.add_option("--max-objects", o.scene.max_objects, "objects per scan, at most")
      ->capture_default_str();
  app.add_option("--distance", o.rig.distance, "camera distance to the objects, mm")
      ->capture_default_str();
  AddThreadsFlag(app, &o.threads);
  bool no_depth_gt = false, no_progress = false;
  app.add_flag(
      "--no-depth-gt", no_depth_gt, "scan layout: skip the full-resolution depth_gt/*.pfm (large)");
  app.add_flag("--no-progress", no_progress, "no progress bar");
  if (const int code = Parse(app, argc, argv); code >= 0) return code;
  o.layout = ParseFlag("--layout", layout, synth::ParseSynthLayout);
  o.write_depth_gt = !no_depth_gt;
  o.progress = !no_progress;
  o.Check();
  LogInfo("synth: " + o.ToString());
  const synth::SynthResult result = synth::Synthesize(o, out_dir);
  for (const synth::SynthScanSummary& s : result.scans) {
    char line[256];
    if (s.num_gt_points > 0) {
      std::snprintf(line,
                    sizeof(line),
                    "%s: %d objects, %lld GT points at %.2f mm, %.1f%% valid GT depth pixels",
                    s.name.c_str(),
                    s.num_objects,
                    static_cast<long long>(s.num_gt_points),
                    s.gt_spacing,
                    100.0 * s.valid_depth_fraction);
    } else {
      std::snprintf(line,
                    sizeof(line),
                    "%s: %d objects, %.1f%% valid GT depth pixels",
                    s.name.c_str(),
                    s.num_objects,
                    100.0 * s.valid_depth_fraction);
    }
    LogInfo(line);
  }
  if (!result.training_root.empty()) LogInfo("training layout: " + result.training_root.string());
  for (const auto& root : result.scan_roots) LogInfo("scan: " + root.string());
  LogInfo("synth: done in " + ProgressBar::FormatDuration(result.seconds));
  return 0;
}

}  // namespace m3vs::cli
