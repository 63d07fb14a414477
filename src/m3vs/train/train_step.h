// One training step, the same for `m3vs train` (Trainer::Step) and the profile's training mode
// (train/profile.h, `m3vs bench`): VGG16 features, forward, loss, backward, the NaN/Inf check and
// the optimiser step (docs/training.md).
#pragma once

#include <ATen/core/Tensor.h>
#include <torch/optim/optimizer.h>

#include <functional>
#include <vector>

#include "m3vs/geometry/views.h"
#include "m3vs/loss/multi_metric_loss.h"
#include "m3vs/loss/vgg16.h"
#include "m3vs/model/m3vsnet.h"
#include "m3vs/train/distributed.h"
#include "m3vs/train/train_options.h"

namespace m3vs::train {

// The depth the loss sees (train.loss_depth): the normal-refined depth when asked for and the
// model computes it (unsupervised only), else the initial soft-argmin depth (the release).
const at::Tensor& SelectLossDepth(const model::M3vsNetOutput& out, const TrainOptions& train);

// What a step works on; the pointers are not owned and must outlive the call.
struct TrainStepModules {
  model::M3vsNet model{nullptr};
  loss::Vgg16 vgg{nullptr};     // null: the loss has no feature-wise term
  std::vector<int> vgg_layers;  // the VGG layers the loss needs (LossOptions::RequiredVggLayers)
  // The loss of the step's inputs (normally MultiMetricLoss::Compute; the profile's staged pass
  // computes it term by term). Only `total` must be defined.
  std::function<loss::LossResult(const loss::LossInputs&)> loss;
  torch::optim::Optimizer* optimizer = nullptr;
  const TrainOptions* train = nullptr;  // mode and loss_depth (SelectLossDepth)
  Distributed* distributed = nullptr;   // null: one process
};

struct TrainStepResult {
  loss::LossResult loss;  // every term of the step's loss
  // false: the loss or a gradient was NaN/Inf (on any rank, which all agree on): no update.
  bool finite = true;
};

// Runs each phase of the step, "vgg_features", "zero_grad", "backward" (with the gradients'
// NaN/Inf check) and "optimizer", by calling body(); the profile times them. The forward
// reports its own stages through the model's StageObserver.
using StepPhaseRunner = std::function<void(const char* phase, const std::function<void()>& body)>;

// One step on `batch` (on the model's device; depth_gt and mask are used by the supervised term):
// VGG features without gradients (first: their activations are freed before the network's, which
// autograd keeps until backward, exist), train mode, zero_grad, forward, the loss on
// SelectLossDepth, and, if the loss is finite, backward. Unless the loss or a gradient is
// non-finite (agreed between the ranks), the gradients are averaged over the ranks and the
// optimiser steps.
TrainStepResult RunTrainStep(const TrainStepModules& modules,
                             const geometry::ViewBatch& batch,
                             const StepPhaseRunner& run = {});

}  // namespace m3vs::train
