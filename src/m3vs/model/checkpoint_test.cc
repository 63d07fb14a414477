#include "m3vs/model/checkpoint.h"

#include <ATen/ATen.h>
#include <torch/csrc/autograd/grad_mode.h>

#include <cstdlib>
#include <fstream>

#include "m3vs/model/model_file.h"
#include "m3vs/util/errors.h"

#include "tests/testing.h"

namespace m3vs::model {
namespace {

bool PythonTorchAvailable() {
  return std::system("/usr/bin/python3 -c 'import torch' > /dev/null 2>&1") == 0;
}

at::Tensor Get(const StateDict& sd, const std::string& name) {
  for (const auto& [n, t] : sd) {
    if (n == name) return t;
  }
  ADD_FAILURE() << "no " << name;
  return {};
}

void Randomize(torch::nn::Module& module) {
  torch::NoGradGuard no_grad;
  for (auto& [name, t] : GetStateDict(module)) {
    if (name.find("running_var") != std::string::npos) {
      t.uniform_(0.5, 1.5);
    } else if (t.is_floating_point()) {
      t.add_(at::randn_like(t) * 0.01);
    }
  }
}

struct SmallInputs {
  at::Tensor images = at::rand({1, 2, 3, 32, 64});
  at::Tensor k = at::tensor({50.0f, 0.0f, 32.0f, 0.0f, 50.0f, 16.0f, 0.0f, 0.0f, 1.0f})
                     .view({1, 1, 3, 3})
                     .expand({1, 2, 3, 3});
  at::Tensor e = at::eye(4).view({1, 1, 4, 4}).repeat({1, 2, 1, 1});
  at::Tensor d = at::linspace(2.0, 3.0, 8).view({1, 8});
};

at::Tensor Depth(M3vsNet& net, const SmallInputs& in) {
  net->eval();
  torch::NoGradGuard no_grad;
  return net->forward({in.images, in.k, in.e, in.d}).depth;
}

TEST(CheckpointTest, PythonReleaseCheckpointLoadsAndReproducesItsDepth) {
  if (!PythonTorchAvailable()) GTEST_SKIP() << "/usr/bin/python3 with torch not available";
  const auto dir = testing::CreateTestDir();
  const auto tools = testing::SourceDir() / "tools";
  const std::string make = "/usr/bin/python3 " + (tools / "release_reference_model.py").string() +
                           " " + dir.string() + " > /dev/null 2>&1";
  ASSERT_EQ(std::system(make.c_str()), 0);
  const std::string exp = "/usr/bin/python3 " + (tools / "export_release_state_dict.py").string() +
                          " " + (dir / "release.ckpt").string() + " " +
                          (dir / "state_dict.pt").string() + " > /dev/null";
  ASSERT_EQ(std::system(exp.c_str()), 0);
  auto state_dict = ReadStateDict(dir / "state_dict.pt");
  EXPECT_EQ(state_dict.size(), 140u);
  M3vsNet net;
  LoadStateDict(*net, state_dict);
  EXPECT_EQ(Get(GetStateDict(*net), "feature.conv0.bn.num_batches_tracked").item<int64_t>(), 1234);
  auto ref = ReadStateDict(dir / "inputs.pt");
  net->eval();
  torch::NoGradGuard no_grad;
  auto out = net->forward(
      {Get(ref, "imgs"), Get(ref, "intrinsics"), Get(ref, "extrinsics"), Get(ref, "depth_values")});
  EXPECT_ALLCLOSE(out.depth, Get(ref, "depth"), 1e-5, 1e-4);
  EXPECT_ALLCLOSE(out.confidence, Get(ref, "confidence"), 1e-4, 1e-4);
  // The same file loads through LoadAnyModel (format detection).
  auto again = LoadAnyModel(dir / "state_dict.pt", M3vsNetOptions{});
  EXPECT_TRUE(at::equal(Get(GetStateDict(*again), "cost_regularization.prob.weight"),
                        Get(state_dict, "cost_regularization.prob.weight")));
}

TEST(CheckpointTest, PickledStateDictRoundTripsWithModulePrefix) {
  const auto dir = testing::CreateTestDir();
  M3vsNet a;
  Randomize(*a);
  StateDict prefixed;
  for (const auto& [n, t] : GetStateDict(*a)) prefixed.emplace_back("module." + n, t);
  WriteStateDict(dir / "sd.pt", prefixed);
  M3vsNet b;
  LoadStateDict(*b, ReadStateDict(dir / "sd.pt"));
  SmallInputs in;
  EXPECT_TRUE(at::equal(Depth(a, in), Depth(b, in)));
}

TEST(CheckpointTest, MismatchesAreCheckpointErrors) {
  M3vsNet net;
  auto sd = GetStateDict(*net);
  auto missing = sd;
  missing.pop_back();
  EXPECT_THROW(LoadStateDict(*net, missing), CheckpointError);
  auto unexpected = sd;
  unexpected.emplace_back("feature.conv99.weight", at::zeros({1}));
  EXPECT_THROW(LoadStateDict(*net, unexpected), CheckpointError);
  auto wrong_shape = sd;
  wrong_shape[0].second = at::zeros({3, 3});
  try {
    LoadStateDict(*net, wrong_shape);
    ADD_FAILURE() << "no exception";
  } catch (const CheckpointError& e) {
    EXPECT_NE(std::string(e.what()).find(wrong_shape[0].first), std::string::npos);
  }
  M3vsNetOptions plain_options;
  plain_options.feature_net = FeatureNetKind::kPlain;
  M3vsNet plain(plain_options);
  EXPECT_THROW(LoadStateDict(*plain, sd), CheckpointError);
}

TEST(CheckpointTest, NativeCheckpointKeepsOptionsAndWeights) {
  const auto dir = testing::CreateTestDir();
  M3vsNetOptions options;
  options.feature_net = FeatureNetKind::kPlain;
  options.alpha1 = 0.25;
  options.tile_size = 64;
  M3vsNet a(options);
  Randomize(*a);
  SaveCheckpoint(dir / "model.m3vs", a);
  auto b = LoadCheckpoint(dir / "model.m3vs");
  EXPECT_EQ(b->options().ToString(), options.ToString());
  SmallInputs in;
  EXPECT_TRUE(at::equal(Depth(a, in), Depth(b, in)));
  auto c = LoadAnyModel(dir / "model.m3vs", M3vsNetOptions{});  // options come from the file
  EXPECT_EQ(c->options().feature_net, FeatureNetKind::kPlain);
}

// Loading is for inference: the model comes back in eval mode (BatchNorm uses running statistics),
// in both formats, even when it was saved in training mode.
TEST(CheckpointTest, LoadedModelsAreInEvalMode) {
  const auto dir = testing::CreateTestDir();
  M3vsNet a;
  a->train();
  SaveCheckpoint(dir / "model.m3vs", a);
  WriteStateDict(dir / "sd.pt", GetStateDict(*a));
  EXPECT_FALSE(LoadCheckpoint(dir / "model.m3vs")->is_training());
  EXPECT_FALSE(LoadAnyModel(dir / "model.m3vs", M3vsNetOptions{})->is_training());
  EXPECT_FALSE(LoadAnyModel(dir / "sd.pt", M3vsNetOptions{})->is_training());
  // eval() reaches the submodules too.
  for (const auto& m : LoadCheckpoint(dir / "model.m3vs")->modules())
    EXPECT_FALSE(m->is_training());
}

// The paper's feature net saves and loads like the others, and its checkpoint names it.
TEST(CheckpointTest, PaperFeatureNetRoundTrips) {
  const auto dir = testing::CreateTestDir();
  M3vsNetOptions options;
  options.feature_net = FeatureNetKind::kPaper;
  M3vsNet a(options);
  Randomize(*a);
  SaveCheckpoint(dir / "paper.m3vs", a);
  auto b = LoadAnyModel(dir / "paper.m3vs", M3vsNetOptions{});
  EXPECT_EQ(b->options().feature_net, FeatureNetKind::kPaper);
  EXPECT_NE(b->options().ToString().find("feature_net=paper"), std::string::npos);
  SmallInputs in;
  EXPECT_TRUE(at::equal(Depth(a, in), Depth(b, in)));
  // A release-net model cannot take the paper net's weights: a clear error, not a crash.
  M3vsNet release;
  EXPECT_THROW(LoadStateDict(*release, GetStateDict(*a)), CheckpointError);
}

TEST(CheckpointTest, BadFilesAreReported) {
  const auto dir = testing::CreateTestDir();
  EXPECT_THROW(ReadStateDict(dir / "missing.pt"), IoError);
  EXPECT_THROW(LoadCheckpoint(dir / "missing.pt"), IoError);
  {
    std::ofstream f(dir / "junk.pt");
    f << "not a checkpoint";
  }
  EXPECT_THROW(ReadStateDict(dir / "junk.pt"), CheckpointError);
  EXPECT_THROW(LoadCheckpoint(dir / "junk.pt"), CheckpointError);
  EXPECT_THROW(LoadAnyModel(dir / "junk.pt", {}), CheckpointError);
  // A pickled non-dict.
  const auto bytes = torch::pickle_save(c10::IValue(at::zeros({2})));
  {
    std::ofstream f(dir / "tensor.pt", std::ios::binary);
    f.write(bytes.data(), bytes.size());
  }
  EXPECT_THROW(ReadStateDict(dir / "tensor.pt"), CheckpointError);
  // A native checkpoint is not a state dict and vice versa.
  M3vsNet net;
  SaveCheckpoint(dir / "model.m3vs", net);
  WriteStateDict(dir / "sd.pt", GetStateDict(*net));
  EXPECT_THROW(LoadCheckpoint(dir / "sd.pt"), CheckpointError);
}

}  // namespace
}  // namespace m3vs::model
