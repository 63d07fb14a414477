// m3vs eval-depth DEPTHS GT --out DIR: depth-map metrics (MAE, fraction within thresholds, in
// scene units and in depth intervals) per view and overall, as JSON plus coloured error maps.
#include <CLI/CLI.hpp>

#include <cstdio>
#include <string>

#include "m3vs/cli/commands.h"
#include "m3vs/cli/flags.h"
#include "m3vs/eval/depth_metrics.h"

namespace m3vs::cli {

int RunEvalDepthCommand(int argc, char** argv) {
  CLI::App app =
      MakeApp("eval-depth",
              "Depth-map metrics. DEPTHS holds depth_est/%08d.pfm (and confidence/); GT is a scan "
              "folder (depth_gt/%08d.pfm, intervals from cams/) or a folder of %08d.pfm.",
              "depths data/dtu_testing/scan1 --out eval-depth");
  std::string depths, gt, out;
  eval::DepthMetricsOptions o;
  bool no_maps = false;
  app.add_option("DEPTHS", depths, "folder with depth_est/")->required();
  app.add_option("GT", gt, "scan folder with depth_gt/, or a folder of %08d.pfm")->required();
  app.add_option("--out", out, "output folder (depth_metrics.json, error_maps/)")->required();
  app.add_option("--thresholds", o.thresholds, "|err| <= t in scene units")->capture_default_str();
  app.add_option("--interval-thresholds", o.interval_thresholds, "|err| / interval <= t")
      ->capture_default_str();
  app.add_option(
         "--interval-scale",
         o.interval_scale,
         "the cams' interval times this, as inference used it (m3vs infer --interval-scale)")
      ->capture_default_str();
  app.add_option("--interval",
                 o.interval,
                 "depth interval, already scaled (0: from the GT scan's cams x --interval-scale)")
      ->capture_default_str();
  app.add_option("--confidence",
                 o.confidence_threshold,
                 "only pixels with confidence > CONF (< 0: all pixels)")
      ->capture_default_str();
  app.add_flag(
      "--range-mask", o.range_mask, "M3VSNet mask: min + interval < gt < min + (D - 2) interval");
  app.add_option("--error-max", o.error_map_max, "colour scale of the error maps (0: max t)")
      ->capture_default_str();
  app.add_flag("--no-error-maps", no_maps, "do not write error_maps/");
  if (const int code = Parse(app, argc, argv); code >= 0) return code;
  o.write_error_maps = !no_maps;
  o.Check();
  const eval::DepthMetrics m = eval::EvaluateDepthFolder(depths, gt, out, o);
  std::printf("%zu views, %lld pixels: MAE %.4f (mean of views) / %.4f (pooled)\n",
              m.views.size(),
              static_cast<long long>(m.pixels),
              m.mae_mean,
              m.mae_pooled);
  for (size_t k = 0; k < m.thresholds.size(); ++k)
    std::printf("  <= %g: %.2f%% (mean of views) / %.2f%% (pooled)\n",
                m.thresholds[k],
                100 * m.within_mean[k],
                100 * m.within_pooled[k]);
  for (size_t k = 0; k < m.within_interval_mean.size(); ++k)
    std::printf("  <= %g intervals: %.2f%% / %.2f%%\n",
                m.interval_thresholds[k],
                100 * m.within_interval_mean[k],
                100 * m.within_interval_pooled[k]);
  return 0;
}

}  // namespace m3vs::cli
