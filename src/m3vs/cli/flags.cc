#include "m3vs/cli/flags.h"

#include <cstdio>

#include "m3vs/pipeline/default_model.h"

namespace m3vs::cli {

CLI::App MakeApp(const std::string& name,
                 const std::string& description,
                 const std::string& example) {
  return CLI::App(description + "\nExample: m3vs " + name + " " + example, "m3vs " + name);
}

int Parse(CLI::App& app, int argc, char** argv) {
  try {
    app.parse(argc, argv);
  } catch (const CLI::CallForHelp&) {
    std::fputs(app.help().c_str(), stdout);
    return 0;
  } catch (const CLI::CallForAllHelp&) {
    std::fputs(app.help("", CLI::AppFormatMode::All).c_str(), stdout);
    return 0;
  } catch (const CLI::ParseError& e) {
    std::fprintf(stderr,
                 "%s: error: %s (see %s --help)\n",
                 app.get_name().c_str(),
                 e.what(),
                 app.get_name().c_str());
    return 1;
  }
  return -1;
}

void AddViewFlags(CLI::App& app, data::ViewOptions* v, bool resolution) {
  app.add_option("--views", v->num_views, "V: the reference view plus V - 1 sources")
      ->capture_default_str()
      ->check(CLI::Range(2, 64));
  app.add_option("--num-depth", v->num_depth, "D: depth hypotheses (a multiple of 8)")
      ->capture_default_str()
      ->check(CLI::Range(8, 4096));
  app.add_option("--interval-scale", v->interval_scale, "scale of the cams' depth interval")
      ->capture_default_str()
      ->check(CLI::PositiveNumber);
  if (!resolution) return;
  app.add_option("--bottom-crop",
                 v->resolution.bottom_crop,
                 "rows cut from the bottom first (DTU test: 16, 1200 -> 1184)")
      ->capture_default_str()
      ->check(CLI::NonNegativeNumber);
  app.add_option(
         "--max-width", v->resolution.max_width, "downscale to at most this width (0 = keep)")
      ->capture_default_str()
      ->check(CLI::NonNegativeNumber);
  app.add_option("--max-height", v->resolution.max_height, "... and this height (0 = keep)")
      ->capture_default_str()
      ->check(CLI::NonNegativeNumber);
}

void AddInferFlags(CLI::App& app, infer::InferOptions* o, InferFlags* f) {
  app.add_option("--device", o->device, "cpu, cuda or cuda:N")->capture_default_str();
  app.add_option(
         "--precision",
         f->precision,
         "auto (bf16 where the CPU/GPU computes it natively, else fp32), fp32, bf16 or fp16 "
         "(CUDA only): the 3-D U-Net's precision")
      ->capture_default_str();
  app.add_option("--tile", o->tile_size, "cost-volume tile side in 1/4-res pixels (0 = whole)")
      ->capture_default_str()
      ->check(CLI::NonNegativeNumber);
  app.add_option("--depth-chunk", o->depth_chunk, "depth planes warped per step")
      ->capture_default_str()
      ->check(CLI::PositiveNumber);
  app.add_option("--depth", f->depth, "the depth maps written: initial or refined")
      ->capture_default_str();
}

void ApplyInferFlags(const InferFlags& f, infer::InferOptions* o) {
  o->precision = ParseFlag("--precision", f.precision, model::ParsePrecision);
  o->depth_output = ParseFlag("--depth", f.depth, infer::ParseDepthOutput);
  o->Check();
}

void AddFusionFlags(CLI::App& app, fusion::FusionOptions* o, std::string* method) {
  app.add_option("--fusion", *method, "mvsnet (fixed thresholds) or dypcd (dynamic consistency)")
      ->capture_default_str();
  app.add_option("--confidence", o->confidence_threshold, "photometric mask: confidence > C")
      ->capture_default_str();
  app.add_option("--conf-quantile",
                 o->confidence_quantile,
                 "per-scene rule: C = min(C, this quantile of the scene's confidences); 0 = off")
      ->capture_default_str();
  app.add_option("--num-sources", o->num_sources, "pair.txt sources checked per view (<= 0: all)")
      ->capture_default_str();
  app.add_option("--min-views", o->min_consistent_views, "mvsnet: consistent sources >= N")
      ->capture_default_str();
  app.add_option("--reproj", o->max_reproj_error, "mvsnet: reprojection error < REPROJ px")
      ->capture_default_str();
  app.add_option(
         "--rel-depth", o->max_relative_depth_diff, "mvsnet: relative depth difference < REL")
      ->capture_default_str();
  app.add_option("--dist-base", o->dynamic_reproj_base, "dypcd: level n allows n * BASE px")
      ->capture_default_str();
  app.add_option("--rel-base",
                 o->dynamic_relative_base,
                 "dypcd: level n allows n * BASE relative depth difference")
      ->capture_default_str();
  app.add_option("--min-level", o->dynamic_min_level, "dypcd: first level")->capture_default_str();
  app.add_option("--max-level", o->dynamic_max_level, "dypcd: last (loosest) level")
      ->capture_default_str();
}

void ApplyFusionFlags(const std::string& method, fusion::FusionOptions* o) {
  o->method = ParseFlag("--fusion", method, fusion::ParseFusionMethod);
  o->Check();
}

void AddCheckpointFlag(CLI::App& app, std::string* checkpoint, const std::string& help) {
  if (checkpoint->empty()) *checkpoint = pipeline::DefaultModel().string();
  app.add_option("--checkpoint", *checkpoint, help + " (default: the shipped model)")
      ->capture_default_str()
      ->check(CLI::ExistingFile);
}

void AddThreadsFlag(CLI::App& app, int* threads) {
  app.add_option("--threads", *threads, "CPU threads (0 = every core)")
      ->capture_default_str()
      ->check(CLI::NonNegativeNumber);
}

void AddNoProgressFlag(CLI::App& app, bool* no_progress) {
  app.add_flag("--no-progress", *no_progress, "no progress bars");
}

}  // namespace m3vs::cli
