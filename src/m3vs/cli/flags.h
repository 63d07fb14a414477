// The flag groups that several commands share, declared once so that one option has one name
// (and one help text and default) everywhere, and the one way every command parses its flags.
#pragma once

#include <CLI/CLI.hpp>

#include <string>

#include "m3vs/data/dataset.h"
#include "m3vs/fusion/depth_fusion.h"
#include "m3vs/infer/depth_inference.h"
#include "m3vs/util/errors.h"

namespace m3vs::cli {

// A command's app: `description`, then "Example: m3vs <name> <example>" (shown by --help).
CLI::App MakeApp(const std::string& name,
                 const std::string& description,
                 const std::string& example);

// Parses argv. Returns -1 to go on, else the exit code: 0 after --help, 1 after a bad flag (its
// cause printed on one line, naming the flag). CLI11's own exit codes (105, 106, ...) are not used,
// so every bad input exits 1, as the library's errors do.
int Parse(CLI::App& app, int argc, char** argv);

// The views: --views, --num-depth, --interval-scale; with `resolution` also --bottom-crop,
// --max-width, --max-height.
void AddViewFlags(CLI::App& app, data::ViewOptions* views, bool resolution = true);

// The inference options: --device, --precision, --tile, --depth-chunk, --depth. The mode strings
// are parsed by the library (model::ParsePrecision, infer::ParseDepthOutput) in ApplyInferFlags.
struct InferFlags {
  std::string precision = "auto";
  std::string depth = "refined";
};
void AddInferFlags(CLI::App& app, infer::InferOptions* options, InferFlags* flags);
void ApplyInferFlags(const InferFlags& flags, infer::InferOptions* options);

// The fusion filter: --fusion (mvsnet | dypcd, fusion::ParseFusionMethod in ApplyFusionFlags),
// --confidence, --conf-quantile, --num-sources, --min-views, and the thresholds of each method.
void AddFusionFlags(CLI::App& app, fusion::FusionOptions* options, std::string* method);
void ApplyFusionFlags(const std::string& method, fusion::FusionOptions* options);

// --checkpoint: an existing file, by default the shipped model (pipeline::DefaultModel()).
void AddCheckpointFlag(CLI::App& app, std::string* checkpoint, const std::string& help);

// --threads: CPU threads (0 = every core).
void AddThreadsFlag(CLI::App& app, int* threads);

// --no-progress: no progress bars (stderr).
void AddNoProgressFlag(CLI::App& app, bool* no_progress);

// Runs parse(value) and names `flag` in the error it throws.
template <typename Parser>
auto ParseFlag(const std::string& flag, const std::string& value, Parser parse) {
  try {
    return parse(value);
  } catch (const std::exception& e) {
    throw InvalidArgument(flag + " " + value + ": " + e.what());
  }
}

}  // namespace m3vs::cli
