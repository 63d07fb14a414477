#include "m3vs/train/checkpoint.h"

#include <ATen/ATen.h>
#include <gtest/gtest.h>
#include <torch/nn/modules/linear.h>
#include <torch/optim/adam.h>

#include <fstream>

#include "m3vs/model/m3vsnet.h"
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

// A training checkpoint loads for inference in eval mode, like model::LoadCheckpoint.
TEST(Checkpoint, LoadAnyModelReturnsEvalMode) {
  const auto dir = testing::CreateTestDir();
  model::M3vsNet net;
  net->train();
  torch::optim::Adam opt(net->parameters());
  TrainState s;
  s.model_options = net->options().ToString();
  s.rng_state = CaptureRngState();
  SaveCheckpoint(dir / "step_00000001.ckpt", *net, opt, s);
  EXPECT_FALSE(LoadAnyModel(dir / "step_00000001.ckpt")->is_training());
}

}  // namespace
}  // namespace m3vs::train
