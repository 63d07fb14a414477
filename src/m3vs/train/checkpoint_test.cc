#include "m3vs/train/checkpoint.h"

#include <ATen/ATen.h>
#include <gtest/gtest.h>
#include <torch/csrc/autograd/grad_mode.h>
#include <torch/nn/modules/linear.h>
#include <torch/optim/adam.h>

#include <fstream>

#include "m3vs/model/checkpoint.h"
#include "m3vs/model/m3vsnet.h"
#include "m3vs/model/model_file.h"
#include "m3vs/train/lr_schedule.h"
#include "m3vs/util/errors.h"

#include "tests/testing.h"

namespace m3vs::train {
namespace {

void Step(torch::nn::Linear& m, torch::optim::Adam& opt) {
  opt.zero_grad();
  auto x = at::randn({5, 4});
  m->forward(x).pow(2).sum().backward();
  opt.step();
}

at::Tensor Flat(torch::nn::Linear& m) {
  std::vector<at::Tensor> v;
  for (auto& p : m->parameters()) v.push_back(p.detach().reshape(-1).clone());
  return at::cat(v);
}

TEST(LrSchedule, PaperScheduleClosedForm) {
  LrScheduleOptions o;
  const double expected[] = {
      1e-3, 5e-4, 5e-4, 2.5e-4, 2.5e-4, 1.25e-4, 1.25e-4, 6.25e-5, 6.25e-5, 6.25e-5};
  for (int e = 0; e < 10; ++e) EXPECT_DOUBLE_EQ(LearningRateAt(o, e), expected[e]) << e;
  o.milestones = {3, 1};
  EXPECT_THROW(o.Check(), InvalidArgument);
}

// Saving, loading and continuing gives the same parameters as never stopping, including the
// RNG stream and Adam's moments.
TEST(Checkpoint, ResumeContinuesExactly) {
  const auto dir = testing::CreateTestDir();
  torch::manual_seed(1);
  torch::nn::Linear a(4, 3);
  torch::optim::Adam opt_a(a->parameters(), torch::optim::AdamOptions(1e-2));
  Step(a, opt_a);
  Step(a, opt_a);
  TrainState s;
  s.epoch = 1;
  s.step_in_epoch = 2;
  s.global_step = 2;
  s.config = "train.lr=0.01\n";
  s.model_options = "linear(4,3)";
  s.vgg_source = "random(seed=0)";
  s.rng_state = CaptureRngState();
  SaveCheckpoint(dir / "c.ckpt", *a, opt_a, s);
  Step(a, opt_a);
  Step(a, opt_a);

  torch::manual_seed(99);  // a different RNG stream and different initial weights
  torch::nn::Linear b(4, 3);
  torch::optim::Adam opt_b(b->parameters(), torch::optim::AdamOptions(1e-2));
  const TrainState r = LoadCheckpoint(dir / "c.ckpt", *b, opt_b, "linear(4,3)");
  EXPECT_EQ(r.epoch, 1);
  EXPECT_EQ(r.step_in_epoch, 2);
  EXPECT_EQ(r.config, s.config);
  EXPECT_EQ(r.vgg_source, s.vgg_source);
  RestoreRngState(r.rng_state);
  Step(b, opt_b);
  Step(b, opt_b);
  EXPECT_ALLCLOSE(Flat(b), Flat(a), 0, 0);
  EXPECT_EQ(LatestCheckpoint(dir), dir / "c.ckpt");
}

TEST(Checkpoint, IncompatibleOrCorruptGivesClearErrors) {
  const auto dir = testing::CreateTestDir();
  torch::nn::Linear a(4, 3);
  torch::optim::Adam opt(a->parameters());
  TrainState s;
  s.model_options = "pyramid";
  SaveCheckpoint(dir / "c.ckpt", *a, opt, s);
  try {
    LoadCheckpoint(dir / "c.ckpt", *a, opt, "plain");
    FAIL();
  } catch (const CheckpointError& e) {
    EXPECT_NE(std::string(e.what()).find("differ"), std::string::npos);
  }
  torch::nn::Linear wrong(5, 3);
  torch::optim::Adam opt_w(wrong->parameters());
  EXPECT_THROW(LoadCheckpoint(dir / "c.ckpt", *wrong, opt_w, ""), CheckpointError);
  {
    std::ofstream out(dir / "bad.ckpt", std::ios::binary);
    out << "this is not a zip archive";
  }
  EXPECT_THROW(ReadTrainState(dir / "bad.ckpt"), CheckpointError);
  // Truncated copy of a real checkpoint.
  const std::string bytes = [&] {
    std::ifstream in(dir / "c.ckpt", std::ios::binary);
    return std::string(std::istreambuf_iterator<char>(in), {});
  }();
  {
    std::ofstream out(dir / "trunc.ckpt", std::ios::binary);
    out << bytes.substr(0, bytes.size() / 2);
  }
  EXPECT_THROW(LoadCheckpoint(dir / "trunc.ckpt", *a, opt, ""), CheckpointError);
  EXPECT_THROW(ReadTrainState(dir / "missing.ckpt"), IoError);
}

// A training checkpoint loads for inference (model::LoadAnyModel) in eval mode, with its weights
// and its stored model options over the fallback's runtime knobs.
TEST(Checkpoint, TrainingCheckpointLoadsThroughModelLoadAnyModel) {
  const auto dir = testing::CreateTestDir();
  model::M3vsNetOptions options;
  options.feature_net = model::FeatureNetKind::kPlain;
  options.normal_depth = false;
  at::manual_seed(11);
  model::M3vsNet net(options);
  {
    torch::NoGradGuard no_grad;
    for (auto& [name, t] : model::GetStateDict(*net)) {
      if (t.is_floating_point()) t.uniform_(0.5, 1.5);
    }
  }
  net->train();
  torch::optim::Adam opt(net->parameters());
  TrainState s;
  s.model_options = net->options().ToString();
  s.rng_state = CaptureRngState();
  SaveCheckpoint(dir / "step_00000001.ckpt", *net, opt, s);
  EXPECT_EQ(model::DetectModelFileFormat(dir / "step_00000001.ckpt"),
            model::ModelFileFormat::kTrainingCheckpoint);
  model::M3vsNetOptions fallback;
  fallback.tile_size = 32;
  const model::M3vsNet loaded = model::LoadAnyModel(dir / "step_00000001.ckpt", fallback);
  EXPECT_FALSE(loaded->is_training());
  EXPECT_EQ(loaded->options().feature_net, model::FeatureNetKind::kPlain);
  EXPECT_FALSE(loaded->options().normal_depth);
  EXPECT_EQ(loaded->options().tile_size, 32);
  const model::StateDict a = model::GetStateDict(*net), b = model::GetStateDict(*loaded);
  ASSERT_EQ(a.size(), b.size());
  for (size_t i = 0; i < a.size(); ++i) {
    EXPECT_EQ(a[i].first, b[i].first);
    EXPECT_TRUE(at::equal(a[i].second, b[i].second)) << a[i].first;
  }
  // Truncated: a CheckpointError naming the file, from detection and from loading.
  const std::string bytes = [&] {
    std::ifstream in(dir / "step_00000001.ckpt", std::ios::binary);
    return std::string(std::istreambuf_iterator<char>(in), {});
  }();
  std::ofstream(dir / "trunc.ckpt", std::ios::binary) << bytes.substr(0, bytes.size() * 3 / 4);
  EXPECT_THROW(model::DetectModelFileFormat(dir / "trunc.ckpt"), CheckpointError);
  EXPECT_THROW(model::LoadAnyModel(dir / "trunc.ckpt"), CheckpointError);
}

}  // namespace
}  // namespace m3vs::train
