#include "m3vs/train/train_step.h"

#include <ATen/ATen.h>
#include <torch/utils.h>

#include <cmath>

#include "m3vs/util/errors.h"

namespace m3vs::train {
namespace {

// Every parameter's gradient (zero where backward gave none, so all ranks reduce the same list).
std::vector<at::Tensor> Gradients(torch::nn::Module& m) {
  std::vector<at::Tensor> grads;
  for (auto& p : m.parameters()) {
    if (!p.grad().defined()) p.mutable_grad() = at::zeros_like(p);
    grads.push_back(p.grad());
  }
  return grads;
}

}  // namespace

const at::Tensor& SelectLossDepth(const model::M3vsNetOutput& out, const TrainOptions& train) {
  const bool use_refined = train.mode != TrainMode::kSupervised &&
                           train.loss_depth == LossDepth::kRefined && out.refined_depth.defined();
  return use_refined ? out.refined_depth : out.depth;
}

TrainStepResult RunTrainStep(const TrainStepModules& m,
                             const geometry::ViewBatch& batch,
                             const StepPhaseRunner& run_phase) {
  CheckArg(m.model && m.loss && m.optimizer && m.train, "RunTrainStep: missing a module");
  const auto run = [&](const char* phase, const std::function<void()>& body) {
    if (run_phase) {
      run_phase(phase, body);
    } else {
      body();
    }
  };
  model::M3vsNet model = m.model;
  loss::VggFeatures features;
  if (m.vgg) {
    run("vgg_features", [&] {
      torch::NoGradGuard no_grad;
      loss::Vgg16 vgg = m.vgg;
      features = loss::ComputeVggFeatures(vgg, batch.images, m.vgg_layers);
    });
  }
  model->train();
  run("zero_grad", [&] { m.optimizer->zero_grad(); });
  loss::LossInputs in;
  {
    const model::M3vsNetOutput out = model->forward(batch);
    in.images = batch.images;
    in.intrinsics = batch.intrinsics;
    in.extrinsics = batch.extrinsics;
    in.depth = SelectLossDepth(out, *m.train);  // autograd keeps what backward needs of `out`
  }
  if (m.vgg) in.features = &features;
  in.depth_gt = batch.depth_gt;
  in.depth_gt_mask = batch.mask;
  TrainStepResult result;
  result.loss = m.loss(in);
  bool finite = std::isfinite(result.loss.total.item<double>());
  if (finite) {
    run("backward", [&] {
      result.loss.total.backward();
      for (auto& g : Gradients(*model)) finite = finite && at::isfinite(g).all().item<bool>();
    });
  }
  if (m.distributed) {
    // Every rank must take (or skip) the same step.
    std::vector<at::Tensor> flag = {at::full({1}, finite ? 1.0f : 0.0f)};
    m.distributed->AllReduceMean(flag);
    finite = flag[0].item<float>() == 1.0f;
  }
  result.finite = finite;
  if (!finite) return result;
  run("optimizer", [&] {
    if (m.distributed) {
      std::vector<at::Tensor> grads = Gradients(*model);
      m.distributed->AllReduceMean(grads);
    }
    m.optimizer->step();
  });
  return result;
}

}  // namespace m3vs::train
