// m3vs bench [--preset NAME | --all | --mode M --width W ...] [--json OUT.json]: per-stage time,
// GFLOP and GFLOP/s of inference or a training step, and the peak RSS (issue 6). The presets are
// the configurations, each with the release's figure on this machine and the goal.
#include <CLI/CLI.hpp>
#include <nlohmann/json.hpp>

#include <cstdio>
#include <cstdlib>
#include <string>
#include <vector>

#include "m3vs/cli/commands.h"
#include "m3vs/cli/flags.h"
#include "m3vs/train/machine_peaks.h"
#include "m3vs/train/profile.h"
#include "m3vs/util/cpu_allocator.h"
#include "m3vs/util/errors.h"
#include "m3vs/util/file_utils.h"
#include "m3vs/util/logging.h"
#include "m3vs/util/system.h"

namespace m3vs::cli {
namespace {

using train::ProfileMode;
using train::ProfileOptions;

struct Preset {
  const char* name;
  ProfileMode mode;
  int64_t width, height, num_depths;
  model::Precision precision;
  const char* release;  // the released code's figure (2 threads, Debian torch 1.13), issue 6
  const char* goal;
};

const std::vector<Preset>& Presets() {
  static const std::vector<Preset> presets = {
      {"train-640",
       ProfileMode::kTrainStep,
       640,
       512,
       192,
       model::Precision::kFloat32,
       "75.7 s/step, 6.2 GB peak RSS",
       "<= 10 s/step, <= 4 GB"},
      {"train-160",
       ProfileMode::kTrainStep,
       160,
       128,
       48,
       model::Precision::kFloat32,
       "1.31 s/step, 0.8 GB peak RSS",
       "<= 0.2 s/step"},
      {"infer-640",
       ProfileMode::kInference,
       640,
       512,
       192,
       model::Precision::kFloat32,
       "15.2 s/view, 2.1 GB peak RSS (cost volume 8.4 s, 3D regularisation 6.1 s)",
       "<= 1.5 s/view"},
      {"infer-dtu",
       ProfileMode::kInference,
       1600,
       1184,
       192,
       model::Precision::kFloat32,
       "97.8 s/view, 10.3 GB peak RSS",
       "<= 10 s/view, <= 5 GiB"},
      {"train-640-bf16",
       ProfileMode::kTrainStep,
       640,
       512,
       192,
       model::Precision::kBFloat16,
       "(fp32 only: 75.7 s/step, 6.2 GB)",
       "<= 10 s/step, <= 4 GB"},
      {"train-160-bf16",
       ProfileMode::kTrainStep,
       160,
       128,
       48,
       model::Precision::kBFloat16,
       "(fp32 only: 1.31 s/step, 0.8 GB)",
       "<= 0.2 s/step"},
      {"infer-640-bf16",
       ProfileMode::kInference,
       640,
       512,
       192,
       model::Precision::kBFloat16,
       "(fp32 only: 15.2 s/view, 2.1 GB)",
       "<= 1.5 s/view"},
      {"infer-dtu-bf16",
       ProfileMode::kInference,
       1600,
       1184,
       192,
       model::Precision::kBFloat16,
       "(fp32 only: 97.8 s/view, 10.3 GB)",
       "<= 5 s/view, <= 3 GiB"},
  };
  return presets;
}

const Preset& FindPreset(const std::string& name) {
  std::string known;
  for (const auto& p : Presets()) {
    if (name == p.name) return p;
    known += std::string(known.empty() ? "" : ", ") + p.name;
  }
  throw InvalidArgument("unknown bench preset '" + name + "' (expected one of " + known + ")");
}

nlohmann::json EnvValue(const char* name) {
  const char* v = std::getenv(name);
  return v ? nlohmann::json(v) : nlohmann::json(nullptr);
}

// GFLOP/s as a percentage of this machine's fp32 peak ("" when the peaks were not measured).
std::string PercentOfPeak(double gflops, double peak) {
  if (peak <= 0) return "";
  char buf[32];
  std::snprintf(buf, sizeof buf, "%9.0f%%", 100.0 * gflops / peak);
  return buf;
}

void PrintResult(const std::string& title,
                 const train::ProfileResult& r,
                 const Preset* preset,
                 double peak_gflops) {
  std::printf("\n== %s: %s\n", title.c_str(), r.options.ToString().c_str());
  std::printf("%-16s %10s %10s %10s%s\n",
              "stage",
              "s",
              "GFLOP",
              "GFLOP/s",
              peak_gflops > 0 ? "    % peak" : "");
  for (const auto& s : r.stages) {
    std::printf("%-16s %10.4f %10.3f %10.2f%s%s\n",
                s.name.c_str(),
                s.seconds,
                s.gflop,
                s.GflopPerSecond(),
                s.gflop_estimated ? "" : PercentOfPeak(s.GflopPerSecond(), peak_gflops).c_str(),
                s.gflop_estimated ? " *" : "");
  }
  const char* full = r.options.mode == ProfileMode::kInference ? "forward (s/view)" : "full step";
  const double full_rate = r.full_seconds > 0 ? r.full_gflop / r.full_seconds : 0.0;
  std::printf("%-16s %10.4f\n%-16s %10.4f %10.3f %10.2f%s\n",
              "stage sum",
              r.stage_sum_seconds,
              full,
              r.full_seconds,
              r.full_gflop,
              full_rate,
              PercentOfPeak(full_rate, peak_gflops).c_str());
  std::printf("peak RSS %.2f GiB (stages one by one: %.2f GiB), %d threads\n",
              r.peak_rss_bytes / 1073741824.0,
              r.staged_peak_rss_bytes / 1073741824.0,
              r.threads);
  std::printf("(* rough element-wise estimate; the others count convolutions)\n");
  if (preset) std::printf("release: %s; goal: %s\n", preset->release, preset->goal);
}

}  // namespace

int RunBenchCommand(int argc, char** argv) {
  CLI::App app = MakeApp(
      "bench",
      "Per-stage time, GFLOP and GFLOP/s of M3VSNet inference or one training step (random "
      "weights, synthetic views), and the peak RSS. First it measures this machine's own sgemm, "
      "conv and copy rates (--no-peaks skips them), so each stage shows as a % of the fastest fp32 "
      "rate. Stages "
      "are timed inside the real model->forward (training: each loss term, backward, Adam).",
      "--preset infer-640 --json bench.json");
  std::string command = "m3vs";
  for (int i = 0; i < argc; ++i) command += std::string(" ") + argv[i];
  ProfileOptions o;
  std::string preset_name, mode = "inference", precision = "fp32", json_path;
  bool all = false;
  int threads = 0;
  app.add_option(
      "--preset", preset_name, "train-640, train-160, infer-640, infer-dtu, and each with -bf16");
  app.add_flag("--all", all, "run every preset");
  auto* mode_opt = app.add_option("--mode", mode, "inference or train")->capture_default_str();
  auto* width_opt = app.add_option("--width", o.width, "image width")->capture_default_str();
  auto* height_opt = app.add_option("--height", o.height, "image height")->capture_default_str();
  auto* depths_opt =
      app.add_option("--num-depth", o.num_depth, "depth hypotheses D")->capture_default_str();
  app.add_option("--views", o.num_views, "views V (reference + sources)")->capture_default_str();
  auto* precision_opt =
      app.add_option(
             "--precision",
             precision,
             "fp32, bf16 or fp16 (CUDA): the 3-D U-Net's precision (float32 master weights)")
          ->capture_default_str();
  app.add_option("--depth-chunk",
                 o.depth_chunk,
                 "inference: cost-volume planes per slab (0 = whole volume), as m3vs infer")
      ->capture_default_str();
  bool no_stages = false;
  app.add_flag("--no-stages",
               no_stages,
               "time only the real call (its peak RSS then excludes the staged pass's heap)");
  app.add_option("--iters", o.iterations, "measured iterations")->capture_default_str();
  app.add_option("--warmup", o.warmup, "untimed iterations first")->capture_default_str();
  app.add_option("--seed", o.seed, "model and input seed")->capture_default_str();
  AddThreadsFlag(app, &threads);
  app.add_option("--device", o.device, "cpu or cuda[:N]")->capture_default_str();
  app.add_option("--json", json_path, "write the results here (JSON, atomically)");
  bool no_peaks = false;
  app.add_flag("--no-peaks",
               no_peaks,
               "skip measuring this machine's sgemm, conv and copy rates (about 5 s) first");
  if (const int code = Parse(app, argc, argv); code >= 0) return code;
  CheckArg(!(all && !preset_name.empty()), "bench: --all and --preset exclude each other");
  o.staged = !no_stages;
  SetNumThreads(threads);

  // (options, preset or null) per run; explicit flags override a preset's values.
  std::vector<std::pair<ProfileOptions, const Preset*>> runs;
  std::vector<const Preset*> presets;
  if (all) {
    for (const auto& p : Presets()) presets.push_back(&p);
  } else if (!preset_name.empty()) {
    presets.push_back(&FindPreset(preset_name));
  }
  for (const Preset* p : presets) {
    ProfileOptions po = o;
    po.mode = mode_opt->count() ? ParseFlag("--mode", mode, train::ParseProfileMode) : p->mode;
    po.width = width_opt->count() ? o.width : p->width;
    po.height = height_opt->count() ? o.height : p->height;
    po.num_depth = depths_opt->count() ? o.num_depth : p->num_depths;
    po.precision = precision_opt->count() ? model::ParsePrecision(precision) : p->precision;
    runs.emplace_back(po, p);
  }
  if (presets.empty()) {
    o.mode = ParseFlag("--mode", mode, train::ParseProfileMode);
    o.precision = model::ParsePrecision(precision);
    runs.emplace_back(o, nullptr);
  }
  for (const auto& run : runs) run.first.Check();  // fail before hours of measuring

  nlohmann::json out = {{"runs", nlohmann::json::array()}};
  train::MachinePeaks peaks;
  if (!no_peaks) {
    train::PeakOptions peak_options;
    peak_options.device = o.device;
    peaks = train::MeasureMachinePeaks(peak_options);
    std::printf("%s\n", peaks.ToString().c_str());
    out["machine"] = nlohmann::json::parse(peaks.ToJson());
  }
  for (const auto& [po, preset] : runs) {
    const std::string title = preset ? preset->name : "custom";
    LogInfo("bench " + title + ": " + po.ToString());
    const train::ProfileResult r = train::RunProfile(po);
    PrintResult(title, r, preset, peaks.Fp32PeakGflops());
    nlohmann::json j = nlohmann::json::parse(train::ToJson(r));
    j["preset"] = preset ? nlohmann::json(preset->name) : nlohmann::json(nullptr);
    if (preset) j["reference"] = {{"release", preset->release}, {"goal", preset->goal}};
    j["env"] = {{"OPENBLAS_CORETYPE", EnvValue("OPENBLAS_CORETYPE")},
                {"OPENBLAS_L2_SIZE", EnvValue("OPENBLAS_L2_SIZE")},
                {"OMP_NUM_THREADS", EnvValue("OMP_NUM_THREADS")},
                {"M3VS_MALLOC", EnvValue("M3VS_MALLOC")}};
    j["memory_mode"] = ToString(CurrentMemoryMode());
    if (const CachingCpuAllocator* a = InstalledCpuAllocator()) {
      const CpuAllocatorStats s = a->Stats();  // over every run so far
      j["cpu_allocator"] = {{"peak_live_bytes", s.peak_live_bytes},
                            {"peak_mapped_bytes", s.peak_mapped_bytes},
                            {"hits", s.hits},
                            {"misses", s.misses},
                            {"unmapped", s.unmapped}};
    }
    j["hardware_threads"] = HardwareThreads();
    j["command"] = command;
    out["runs"].push_back(j);
    // Rewritten after every run, so a long --all keeps what it has measured.
    if (!json_path.empty()) {
      const std::string text = out.dump(2) + "\n";
      WriteStreamAtomically(json_path, [&](std::ostream& s) { s << text; });
    }
  }
  if (!json_path.empty()) std::printf("\nwrote %s\n", json_path.c_str());
  return 0;
}

}  // namespace m3vs::cli
