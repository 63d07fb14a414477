#include "m3vs/pipeline/demo.h"

#include "m3vs/pipeline/default_model.h"
#include "m3vs/pipeline/summary_page.h"
#include "m3vs/util/errors.h"
#include "m3vs/util/file_utils.h"
#include "m3vs/util/logging.h"
#include "m3vs/util/system.h"

namespace m3vs::pipeline {

namespace fs = std::filesystem;

synth::SynthOptions DemoOptions::DefaultSynth() {
  synth::SynthOptions so;
  so.layout = synth::SynthLayout::kScan;
  so.width = 640;
  so.height = 512;
  so.rig.num_views = 16;
  so.seed = 7;
  so.max_gt_points = 1500000;
  return so;
}

ReconstructOptions DemoOptions::DefaultReconstruct() {
  ReconstructOptions ro;
  ro.view.num_depth = 48;
  ro.view.interval_scale = 4.24;
  ro.infer.depth_output = infer::DepthOutput::kRefined;
  ro.fusion.num_sources = 6;
  return ro;
}

void DemoOptions::Check() const {
  CheckArg(!out.empty(), "the demo needs an output folder");
  if (!real) {
    CheckArg(synth.rig.num_views >= 2, "the demo needs at least 2 views");
    CheckArg(synth.width >= 32 && synth.height >= 32, "the demo images must be at least 32x32");
  }
  reconstruct.Check();
}

std::string DemoOptions::ToString() const {
  return std::string(real ? "real" : "synthetic") + " demo -> " + out.string() +
         (checkpoint.empty() ? "" : ", model " + checkpoint.string());
}

namespace {

DemoReport RunRealDemo(const DemoOptions& o) {
  const fs::path checkpoint = o.checkpoint.empty() ? DefaultModel() : o.checkpoint;
  if (!fs::exists(checkpoint)) throw IoError(checkpoint, "the model is missing (--checkpoint)");
  const fs::path scan = RealDemoScan();
  RequireDirectory(scan);
  // The shipped real model's setting: D = 192 at the cams' intervals, full 768x512 resolution.
  ReconstructOptions ro;
  ro.infer = o.reconstruct.infer;
  ro.threads = o.reconstruct.threads;
  Timer timer;
  LogInfo("reconstructing the real scan " + scan.string() + " with " + checkpoint.string());
  DemoReport report;
  report.reconstruction = Reconstruct(scan, checkpoint, o.out / "real", ro);
  WriteSummaryPages(report.reconstruction,
                    "m3vs demo --real",
                    "Strecha Herz-Jesus-P8 (8 real photographs, 768x512, ground-truth cameras; "
                    "CVPR 2008), reconstructed by " +
                        checkpoint.string() +
                        " and scored against its sparse points (SIFT tracks triangulated with "
                        "the GT cameras). No model was trained on this scan.");
  report.seconds = timer.Seconds();
  return report;
}

}  // namespace

DemoReport RunDemo(const DemoOptions& o) {
  o.Check();
  if (o.real) return RunRealDemo(o);
  const fs::path checkpoint = o.checkpoint.empty() ? DefaultSyntheticModel() : o.checkpoint;
  if (!fs::exists(checkpoint)) {
    throw IoError(checkpoint, "the demo model is missing (set M3VS_MODEL or --checkpoint)");
  }
  Timer timer;
  LogInfo("1/3 rendering a synthetic scan (" + std::to_string(o.synth.rig.num_views) + " views, " +
          std::to_string(o.synth.width) + "x" + std::to_string(o.synth.height) + ")");
  const synth::SynthResult scene = synth::Synthesize(o.synth, o.out / "data");
  const fs::path scan = scene.scan_roots.at(0);
  LogInfo("2/3 reconstructing with " + checkpoint.string());
  DemoReport report;
  report.reconstruction = Reconstruct(scan, checkpoint, o.out / "reconstruction", o.reconstruct);
  LogInfo("3/3 writing the summary");
  WriteSummaryPages(report.reconstruction,
                    "m3vs demo",
                    "A synthetic scan with exact ground truth (m3vs synth, seed " +
                        std::to_string(o.synth.seed) + "), reconstructed by the model " +
                        checkpoint.string() +
                        " and scored with the DTU protocol against its GT surface.");
  report.seconds = timer.Seconds();
  return report;
}

}  // namespace m3vs::pipeline
