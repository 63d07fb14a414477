// m3vs fuse SCAN DEPTHS --out cloud.ply: photometric + geometric filtering of the depth maps in
// DEPTHS (depth_est/, confidence/, optional normal/) with the cameras, images and pair.txt of
// SCAN, fused into one coloured binary PLY (see docs/fusion-and-evaluation.md).
#include <CLI/CLI.hpp>

#include <cstdio>
#include <string>

#include "m3vs/cli/commands.h"
#include "m3vs/cli/flags.h"
#include "m3vs/fusion/depth_fusion.h"
#include "m3vs/fusion/fusion_io.h"
#include "m3vs/io/ply.h"
#include "m3vs/util/logging.h"

namespace m3vs::cli {

int RunFuseCommand(int argc, char** argv) {
  CLI::App app = MakeApp("fuse",
                         "Fuse depth maps into a point cloud (MVSNet / M3VSNet filter, or dypcd). "
                         "SCAN holds cams/, images/ and pair.txt; DEPTHS holds depth_est/%08d.pfm, "
                         "confidence/%08d.pfm and optionally normal/%08d.pfm (m3vs infer).",
                         "data/scan1 depths --out cloud.ply --fusion dypcd");
  std::string scan, depths, out, masks, method = "mvsnet";
  fusion::FusionOptions options;
  bool no_color = false, no_normals = false, no_progress = false;
  app.add_option("SCAN", scan, "scan folder (cams/, images/, pair.txt)")->required();
  app.add_option("DEPTHS", depths, "folder with depth_est/ and confidence/")->required();
  app.add_option("--out", out, "output PLY (binary, x y z [nx ny nz] red green blue)")->required();
  app.add_option("--masks", masks, "also write %08d_photo|geo|final.png masks to this folder");
  app.add_flag("--no-color", no_color, "do not read the images (points get no colour)");
  app.add_flag("--no-normals", no_normals, "ignore normal/ even if present");
  AddFusionFlags(app, &options, &method);
  app.add_option("--depth-scale",
                 options.depth_scale,
                 "depth-map / image scale for DEPTHS without cams/ (0 = auto: exact ratio, or 1/f "
                 "for a cropped grid); depth maps with their cams/ ignore it")
      ->capture_default_str();
  AddThreadsFlag(app, &options.threads);
  AddNoProgressFlag(app, &no_progress);
  if (const int code = Parse(app, argc, argv); code >= 0) return code;
  options.keep_masks = !masks.empty();
  options.show_progress = !no_progress;
  ApplyFusionFlags(method, &options);
  fusion::FusionLoadOptions load;
  load.load_images = !no_color;
  load.load_normals = !no_normals;
  load.num_sources = options.num_sources;
  load.threads = options.threads;
  load.show_progress = !no_progress;
  const fusion::FusionInputs inputs = fusion::LoadFusionInputs(scan, depths, load);
  LogInfo(options.ToString());
  const fusion::FusionResult result = fusion::FuseDepthMaps(inputs.views, inputs.pairs, options);
  io::WritePly(out, result.cloud);
  if (!masks.empty()) fusion::WriteFusionMasks(masks, result.masks);
  int64_t valid = 0, photo = 0, geo = 0;
  for (const auto& s : result.stats) {
    valid += s.valid;
    photo += s.photo;
    geo += s.geo;
  }
  std::printf("fused %zu points from %zu views in %.2fs (valid %lld, photo %lld, geo %lld) -> %s\n",
              result.cloud.size(),
              result.stats.size(),
              result.seconds,
              static_cast<long long>(valid),
              static_cast<long long>(photo),
              static_cast<long long>(geo),
              out.c_str());
  return 0;
}

}  // namespace m3vs::cli
