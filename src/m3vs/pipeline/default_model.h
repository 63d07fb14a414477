// The files that ship with the source tree and that commands use when no path is given: the
// models (models/) and the real demo scan (data/real/).
#pragma once

#include <filesystem>

namespace m3vs::pipeline {

// The source tree this build came from (M3VS_SOURCE_DIR at configure time).
std::filesystem::path SourceDir();

// models/NAME of the source tree.
std::filesystem::path ShippedModel(const char* name);

// The model used when --checkpoint is not given: $M3VS_MODEL, else models/m3vs-real.ckpt
// (trained without labels on real photographs), else models/m3vs-synthetic.ckpt.
std::filesystem::path DefaultModel();

// The synthetic demo's model: $M3VS_MODEL, else models/m3vs-synthetic.ckpt.
std::filesystem::path DefaultSyntheticModel();

// data/real/herz-jesus-p8: the real scan of `m3vs demo --real` (data/real/README.md).
std::filesystem::path RealDemoScan();

}  // namespace m3vs::pipeline
