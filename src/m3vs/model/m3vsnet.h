// M3VSNet: pyramid features -> variance cost volume -> 3-D U-Net -> soft-argmin depth and
// photometric confidence -> normal-depth consistency (normals and refined depth).
#pragma once

#include <ATen/core/Tensor.h>
#include <torch/nn/module.h>
#include <torch/nn/pimpl.h>

#include <string>

#include "m3vs/geometry/projection.h"
#include "m3vs/geometry/views.h"
#include "m3vs/model/cost_regularization.h"
#include "m3vs/model/cost_volume.h"
#include "m3vs/model/feature_net.h"
#include "m3vs/model/normal_depth.h"
#include "m3vs/model/precision.h"
#include "m3vs/model/stage_observer.h"

namespace m3vs::model {

struct M3vsNetOptions {
  // Feature extractor: the release's pyramid (default: the shipped models and the release's
  // weights use it), the paper's (kPaper) or MVSNet's plain net, the "without pyramid" ablation.
  // Changes the parameters.
  FeatureNetKind feature_net = FeatureNetKind::kRelease;
  // Compute normals and the normal-refined depth (paper §3.2).
  bool normal_depth = true;
  // Edge-aware weight exp(-alpha1 |grad I|) of the depth refinement (paper: 0.1).
  double alpha1 = 0.1;
  // Which refinement: the paper's, or the release's code as it runs (normal_depth.h). Does not
  // change the parameters. The release's loss never sees it (train.loss_depth: initial).
  NormalDepthVariant normal_depth_variant = NormalDepthVariant::kPaper;
  // Also return the probability volume (B, D, H/4, W/4).
  bool return_prob_volume = false;
  // Compute precision of the 3-D U-Net (training and inference). kAuto is resolved when the
  // model is built (for the CPU) and by SetOptions (for the device the weights are on); a model
  // built with kAuto and then moved to CUDA keeps the CPU's answer until SetOptions.
  Precision precision = Precision::kFloat32;
  // Inference only (ignored while autograd records or the module trains): the cost volume is
  // built and fed to the U-Net's first layer this many depth planes at a time (plus one halo
  // plane each side), so the whole (B, 32, D, H/4, W/4) volume is never held; 0 = all at once.
  int64_t depth_chunk = 0;
  // Side, in 1/4-resolution pixels (multiple of 8), of the square tiles in which the cost volume
  // is built and regularised; 0 = the whole image at once. Tiles overlap by tile_margin
  // (multiple of 8, >= CostRegNet::kReceptiveRadius), so the result equals the untiled one.
  int64_t tile_size = 0;
  int64_t tile_margin = 32;

  void Check() const;
  // One line "key=value key=value ..." that Parse() reads back (stored in native checkpoints).
  std::string ToString() const;
  static M3vsNetOptions Parse(const std::string& text);
};

struct M3vsNetOutput {
  at::Tensor depth;          // (B, H/4, W/4) float32: initial (soft-argmin) depth
  at::Tensor refined_depth;  // (B, H/4, W/4) float32: normal-refined depth (normal_depth only)
  at::Tensor confidence;     // (B, H/4, W/4) float32 in [0, 1]: photometric confidence
  at::Tensor normals;        // (B, 3, H/4, W/4) float32 camera-frame unit normals (normal_depth)
  at::Tensor prob_volume;    // (B, D, H/4, W/4) float32 (return_prob_volume only)
};

class M3vsNetImpl : public torch::nn::Module {
 public:
  explicit M3vsNetImpl(const M3vsNetOptions& options = {});

  // The batch's images, intrinsics (at the IMAGE resolution, divided by 4 inside), extrinsics
  // and depth_values (geometry/views.h), all on one device; depth_gt and mask are not used.
  // Beyond ViewBatch's shapes: V >= 2, H and W multiples of 32, D a multiple of 8; images may be
  // any floating dtype (the cameras and hypotheses are taken in float32).
  M3vsNetOutput forward(const geometry::ViewBatch& batch);

  // Stages of forward(), public for tests:
  // features of one view: (B, 3, H, W) -> (B, 32, H/4, W/4), in the parameters' dtype (with
  // views > 1: that many view groups along B, batch-normalised per view);
  at::Tensor ExtractFeatures(const at::Tensor& image, int64_t views = 1);
  // features of every view, (B, V, 3, H, W) -> (B, V, 32, H/4, W/4), in the dtype the cost volume
  // takes (bf16 for a bf16 model on the CPU, float32 otherwise);
  at::Tensor ViewFeatures(const at::Tensor& images);
  // logits (B, D, H/4, W/4) from features (B, V, 32, H/4, W/4) and 1/4-resolution intrinsics:
  // the variance volume (depth slabs and tiles in inference) through the 3-D U-Net.
  at::Tensor RegularizedLogits(const at::Tensor& features,
                               const at::Tensor& intrinsics_quarter,
                               const at::Tensor& extrinsics,
                               const at::Tensor& depth_values);

  // forward() reports its stages to `observer` (not owned; nullptr: none) until it is replaced.
  void SetStageObserver(StageObserver* observer) { observer_ = observer; }
  StageObserver* stage_observer() const { return observer_; }

  const M3vsNetOptions& options() const { return options_; }
  // Runtime options (everything but feature_net) may change after construction.
  void SetOptions(const M3vsNetOptions& options);

  CostRegNet cost_regularization{nullptr};

 private:
  // The network's one cost-volume kernel choice for inputs on `device` (CostVolumeBuilder).
  CostVolumeBuilder MakeCostVolumeBuilder(const c10::Device& device) const;
  at::Tensor ViewFeatures(const at::Tensor& images, const CostVolumeBuilder& builder);
  at::Tensor RegularizedLogits(const at::Tensor& features,
                               const at::Tensor& intrinsics_quarter,
                               const at::Tensor& extrinsics,
                               const at::Tensor& depth_values,
                               CostVolumeBuilder& builder);
  // Logits of one tile (`window`) of the reference grid.
  at::Tensor Regularize(const at::Tensor& features,
                        const at::Tensor& intrinsics_quarter,
                        const at::Tensor& extrinsics,
                        const at::Tensor& depth_values,
                        const geometry::PixelWindow& window,
                        const CostVolumeBuilder& builder);
  // The variance volume (B, 32, D, h, w) of `window` in the U-Net's dtype, into `out` if defined
  // (CostVolumeBuilder::Build); depth chunks apply in inference.
  at::Tensor CostVolume(const at::Tensor& features,
                        const at::Tensor& intrinsics_quarter,
                        const at::Tensor& extrinsics,
                        const at::Tensor& depth_values,
                        const geometry::PixelWindow& window,
                        const CostVolumeBuilder& builder,
                        const at::Tensor& out);

  M3vsNetOptions options_;
  StageObserver* observer_ = nullptr;
  // Exactly one is set and registered as "feature".
  PyramidFeatureNet release_{nullptr};
  PaperFeatureNet paper_{nullptr};
  PlainFeatureNet plain_{nullptr};
};
TORCH_MODULE(M3vsNet);

// Number of trainable parameters (the release's M3VSNet: 679,409).
int64_t CountParameters(const torch::nn::Module& module);

}  // namespace m3vs::model
