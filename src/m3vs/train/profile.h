// Per-stage profile of M3VSNet inference and of one training step (issue 6, `m3vs bench`): a
// randomly initialised model on synthetic inputs from a small fronto-parallel rig. The staged
// pass times the real model->forward through its stage observer (model/stage_observer.h:
// features, cost volume, 3-D regularisation, head, normal-depth) and, for training, VGG features,
// each loss term, backward and Adam one by one. The real end-to-end call (model->forward without
// an observer, or a whole training step as Trainer::Step takes it) is timed too, so that the sum
// of the stages can be checked against it.
#pragma once

#include <cstdint>
#include <string>
#include <vector>

#include "m3vs/model/m3vsnet.h"

namespace m3vs::train {

enum class ProfileMode {
  kInference,  // eval mode under InferenceMode; one forward = one reference view
  kTrainStep,  // train mode: forward, paper multi-metric loss (VGG16 feature term), backward, Adam
};
std::string ToString(ProfileMode mode);                 // "inference", "train"
ProfileMode ParseProfileMode(const std::string& name);  // the inverse; InvalidArgument

struct ProfileOptions {
  ProfileMode mode = ProfileMode::kInference;
  int64_t width = 640;  // image size, multiples of 32
  int64_t height = 512;
  int64_t num_depth = 192;  // D, a multiple of 8
  int64_t num_views = 3;    // V >= 2 (reference + sources)
  int64_t batch = 1;        // B
  // kBFloat16: the U-Net in bf16 (training: float32 master weights and a bf16 VGG16).
  model::Precision precision = model::Precision::kFloat32;
  // Inference: cost-volume planes built per step (M3vsNetOptions::depth_chunk), as `m3vs infer`.
  int64_t depth_chunk = 16;
  // Also run the stages one by one (interleaved with the real call). Off: only the real call
  // runs, so its peak RSS is not raised by the heap the staged pass leaves for reuse.
  bool staged = true;
  int64_t warmup = 1;          // untimed iterations first (allocator, oneDNN primitive caches)
  int64_t iterations = 1;      // timed iterations; stage times are their means
  uint64_t seed = 1;           // model initialisation and the random images
  std::string device = "cpu";  // "cpu", "cuda", "cuda:N"

  void Check() const;  // throws InvalidArgument
  std::string ToString() const;
};

struct StageTime {
  std::string name;    // "features", "cost_volume", "regularization", "head", ...
  double seconds = 0;  // wall time, mean over the measured iterations
  double gflop = 0;    // work of one iteration (see gflop_estimated)
  // false: analytic count of the stage's convolutions (2 * MACs; BN, ReLU, resizes not counted).
  // true: a rough element-wise estimate (memory-bound stages, backward = 2 x forward, Adam).
  bool gflop_estimated = false;
  double GflopPerSecond() const { return seconds > 0 ? gflop / seconds : 0; }
};

struct ProfileResult {
  ProfileOptions options;
  int threads = 0;            // at::get_num_threads() during the run
  std::string torch_version;  // of the LibTorch headers the binary was built with
  int64_t parameters = 0;     // trainable parameters of the model
  std::vector<StageTime> stages;
  double stage_sum_seconds = 0;  // sum of the stage means
  // The real call, mean over the measured iterations: model->forward (inference, = seconds per
  // reference view) or one whole training step (zero_grad, forward, VGG, loss, backward, Adam).
  double full_seconds = 0;
  double full_gflop = 0;  // sum of the stage GFLOP
  // Peak RSS (VmHWM, reset before each measured pass; the largest) while the real call ran, and
  // while the stages ran one by one (they keep a few more intermediates alive). 0 where unknown.
  int64_t peak_rss_bytes = 0;
  int64_t staged_peak_rss_bytes = 0;

  // The stage of that name, or nullptr.
  const StageTime* Find(const std::string& name) const;
};

// Runs the profile (seeds torch with options.seed; uses the current at::get_num_threads()).
ProfileResult RunProfile(const ProfileOptions& options);

// One JSON object: {"config": {...}, "threads", "torch_version", "parameters", "stages": [{"name",
// "seconds", "gflop", "gflop_per_s", "gflop_estimated"}...], "totals": {"stage_sum_seconds",
// "full_seconds", "full_gflop", "full_gflop_per_s"}, "peak_rss_bytes", "staged_peak_rss_bytes"}.
std::string ToJson(const ProfileResult& result);

// Analytic convolution cost (2 x MACs, in GFLOP) of the networks, for an image of width x height.
// A transposed convolution counts Cin * Cout * k^3 MACs per INPUT voxel (what it computes).
double FeatureNetGflop(model::FeatureNetKind kind, int64_t width, int64_t height);  // per view
// The 3-D U-Net on a (32, D, h, w) volume (h, w: the 1/4-resolution grid).
double CostRegNetGflop(int64_t num_depths, int64_t h, int64_t w);
// VGG16 features[0..deepest_layer] on one width x height image.
double Vgg16Gflop(int64_t width, int64_t height, int deepest_layer);

}  // namespace m3vs::train
