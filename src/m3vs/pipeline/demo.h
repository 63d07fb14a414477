// `m3vs demo`: a synthetic scan with exact ground truth (or, with `real`, the shipped real scan),
// reconstructed with a shipped model, evaluated, and summarised in OUT/.../summary.html.
#pragma once

#include <filesystem>
#include <string>

#include "m3vs/pipeline/reconstruct.h"
#include "m3vs/synth/synthesize.h"

namespace m3vs::pipeline {

struct DemoOptions {
  std::filesystem::path out = "m3vs-demo";
  std::filesystem::path checkpoint;  // empty: DefaultSyntheticModel(), or DefaultModel() if real
  bool real = false;                 // data/real/herz-jesus-p8 instead of a synthetic scan
  synth::SynthOptions synth = DefaultSynth();
  ReconstructOptions reconstruct = DefaultReconstruct();

  // 16 views of 640x512, seed 7, DTU-scan layout.
  static synth::SynthOptions DefaultSynth();
  // As the shipped synthetic model was trained (configs/default-synthetic-unsupervised.json):
  // 48 planes of 4.24 x the cams' interval, refined depth, 6 fusion sources.
  static ReconstructOptions DefaultReconstruct();
  void Check() const;
  std::string ToString() const;
};

struct DemoReport {
  ReconstructReport reconstruction;  // reconstruction.out holds summary.html
  double seconds = 0;                // the whole demo, synthesis included
};

// OUT/data/scan1 (synthetic only), then OUT/reconstruction/ (or OUT/real/) with the summary pages.
DemoReport RunDemo(const DemoOptions& options);

}  // namespace m3vs::pipeline
