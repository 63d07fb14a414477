// m3vs: a thin command table over the library (after COLMAP's exe/colmap.cc).
#include <c10/util/Exception.h>

#include <cstdio>
#include <cstring>
#include <exception>
#include <string>
#include <utility>
#include <vector>

#include "m3vs/cli/commands.h"
#include "m3vs/util/errors.h"
#include "m3vs/util/logging.h"
#include "m3vs/util/system.h"

namespace {

using CommandFunc = int (*)(int, char**);

struct Command {
  const char* name;
  CommandFunc run;
  const char* help;
};

const std::vector<Command>& Commands() {
  using namespace m3vs::cli;
  static const std::vector<Command> commands = {
      // name, function, one-line help. Keep in pipeline order.
      {"synth", RunSynthCommand, "render synthetic scenes with exact GT (DTU layouts)"},
      {"import-colmap", RunImportColmapCommand, "COLMAP model + undistorted images -> scan folder"},
      {"inspect", RunInspectCommand, "check a data folder's layout; summary and every problem"},
      {"train", RunTrainCommand, "train M3VSNet (unsupervised multi-metric loss, or supervised)"},
      {"infer", RunInferCommand, "depth, confidence and normal maps of scans with a checkpoint"},
      {"fuse", RunFuseCommand, "filter and fuse depth maps into a point cloud (mvsnet, dypcd)"},
      {"eval-depth", RunEvalDepthCommand, "depth-map metrics against GT depths (JSON, error maps)"},
      {"eval-sparse",
       RunEvalSparseCommand,
       "depth maps and clouds vs sparse points (sparse_gt, COLMAP)"},
      {"adapt", RunAdaptCommand, "self-supervised fine-tuning on one scan (no ground truth)"},
      {"eval-dtu",
       RunEvalDtuCommand,
       "DTU accuracy / completeness / overall (one scan or a batch)"},
      {"eval-tnt", RunEvalTntCommand, "Tanks and Temples precision / recall / F-score at tau"},
      {"reconstruct", RunReconstructCommand, "infer + fuse + evaluate a scan, with a summary"},
      {"demo", RunDemoCommand, "synthetic scan -> default model -> evaluated point cloud"},
      {"eval-cloud", RunEvalCloudCommand, "cloud vs GT cloud without masks (synthetic scenes)"},
      {"bench", RunBenchCommand, "per-stage time, GFLOP/s and peak RSS (inference, training step)"},
  };
  return commands;
}

void PrintHelp() {
  std::printf("m3vs %s: unsupervised multi-metric multi-view stereo (M3VSNet)\n\n", M3VS_VERSION);
  std::printf("usage: m3vs <command> [options]   (m3vs <command> --help for its options)\n\n");
  for (const auto& c : Commands()) std::printf("  %-16s %s\n", c.name, c.help);
  std::printf("  %-16s %s\n  %-16s %s\n", "help", "this list", "version", "print the version");
}

}  // namespace

int main(int argc, char** argv) {
  if (argc < 2 || !std::strcmp(argv[1], "help") || !std::strcmp(argv[1], "--help") ||
      !std::strcmp(argv[1], "-h")) {
    PrintHelp();
    return argc < 2 ? 1 : 0;
  }
  if (!std::strcmp(argv[1], "version") || !std::strcmp(argv[1], "--version")) {
    std::printf("m3vs %s\n", M3VS_VERSION);
    return 0;
  }
  for (const auto& c : Commands()) {
    if (std::string(argv[1]) != c.name) continue;
    try {
      // Before the first large tensor (util/system.h); inside the try: an unwritable
      // M3VS_ALLOC_TRACE is an IoError like any other.
      m3vs::ReuseFreedMemory();
      return c.run(argc - 1, argv + 1);
    } catch (const m3vs::Error& e) {
      m3vs::LogError(e.what());
    } catch (const c10::Error& e) {
      m3vs::LogError(std::string("tensor error: ") + e.what_without_backtrace());
    } catch (const std::exception& e) {
      m3vs::LogError(std::string("unexpected error: ") + e.what());
    }
    return 1;
  }
  std::fprintf(stderr, "m3vs: unknown command '%s'\n\n", argv[1]);
  PrintHelp();
  return 1;
}
