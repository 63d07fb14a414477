// m3vs import-colmap MODEL IMAGES OUT: a COLMAP sparse model plus its undistorted images ->
// an m3vs scan folder (see m3vs/io/colmap_import.h and docs/colmap.md).
#include <CLI/CLI.hpp>

#include <string>

#include "m3vs/cli/commands.h"
#include "m3vs/cli/flags.h"
#include "m3vs/io/colmap_import.h"
#include "m3vs/util/logging.h"

namespace m3vs::cli {

int RunImportColmapCommand(int argc, char** argv) {
  CLI::App app =
      MakeApp("import-colmap",
              "Convert a COLMAP model (undistorted: run `colmap image_undistorter` first) and its "
              "images into an m3vs scan folder: images/, cams/, pair.txt, image_ids.txt",
              "dense/sparse dense/images my-scan");
  std::string model_dir, images_dir, out_dir;
  io::ColmapImportOptions options;
  app.add_option("MODEL", model_dir, "COLMAP model folder (cameras/images/points3D .bin or .txt)")
      ->required();
  app.add_option("IMAGES", images_dir, "undistorted image folder (e.g. DENSE/images)")->required();
  app.add_option("OUT", out_dir, "output scan folder")->required();
  app.add_option("--depth-quantile-low",
                 options.depth_quantile_low,
                 "depth_min quantile of the observed point depths")
      ->capture_default_str();
  app.add_option("--depth-quantile-high",
                 options.depth_quantile_high,
                 "depth_max quantile of the observed point depths")
      ->capture_default_str();
  app.add_option("--num-depth",
                 options.depth_num,
                 "number of depth hypotheses; 0 = inverse-depth rule per image")
      ->capture_default_str();
  app.add_option("--interval-scale", options.interval_scale, "divides the depth interval")
      ->capture_default_str();
  app.add_option("--theta0", options.theta0, "view selection: preferred angle (degrees)")
      ->capture_default_str();
  app.add_option("--sigma1", options.sigma1, "view selection: sigma below theta0 (degrees)")
      ->capture_default_str();
  app.add_option("--sigma2", options.sigma2, "view selection: sigma above theta0 (degrees)")
      ->capture_default_str();
  app.add_option("--num-sources", options.num_sources, "sources listed per view in pair.txt")
      ->capture_default_str();
  bool no_images = false;
  app.add_flag("--no-images", no_images, "write cams, pair.txt and image_ids.txt only");
  if (const int code = Parse(app, argc, argv); code >= 0) return code;
  options.write_images = !no_images;
  options.Check();
  LogInfo(options.ToString());
  const io::ColmapImportResult result = io::ImportColmap(model_dir, images_dir, out_dir, options);
  LogInfo("wrote " + std::to_string(result.num_views) + " views to " + result.scan_dir.string());
  return 0;
}

}  // namespace m3vs::cli
