#include "m3vs/model/m3vsnet.h"

#include <ATen/ATen.h>
#include <c10/core/InferenceMode.h>
#include <torch/csrc/autograd/grad_mode.h>

#include <fstream>
#include <functional>
#include <iostream>
#include <map>
#include <sstream>
#include <string>
#include <vector>

#include "m3vs/model/checkpoint.h"
#include "m3vs/model/cost_volume.h"
#include "m3vs/util/errors.h"

#include "tests/testing.h"

namespace m3vs::model {
namespace {

using Inputs = geometry::ViewBatch;

// A random scene: V views translated along x, intrinsics at image resolution.
Inputs MakeInputs(int64_t b, int64_t v, int64_t h, int64_t w, int64_t d) {
  Inputs in;
  in.images = at::rand({b, v, 3, h, w});
  auto k = at::tensor({0.8f * w, 0.0f, w / 2.0f, 0.0f, 0.8f * w, h / 2.0f, 0.0f, 0.0f, 1.0f});
  in.intrinsics = k.view({1, 1, 3, 3}).expand({b, v, 3, 3}).contiguous();
  in.extrinsics = at::eye(4).view({1, 1, 4, 4}).repeat({b, v, 1, 1});
  for (int64_t i = 0; i < v; ++i) in.extrinsics.select(1, i)[0][0][3] = -0.1f * i;
  in.depth_values = at::linspace(2.0, 4.0, d).view({1, d}).expand({b, d}).contiguous();
  return in;
}

M3vsNetOutput RunNet(M3vsNet& net, const Inputs& in) { return net->forward(in); }

// Random BatchNorm statistics, so eval-mode BN is not the identity.
void RandomizeBatchNorm(torch::nn::Module& module) {
  torch::NoGradGuard no_grad;
  for (auto& [name, t] : GetStateDict(module)) {
    if (name.find("running_var") != std::string::npos) t.uniform_(0.5, 1.5);
    if (name.find("running_mean") != std::string::npos) t.normal_(0, 0.1);
  }
}

TEST(M3vsNetTest, ParameterCountsMatchTheRelease) {
  M3vsNet pyramid;
  EXPECT_EQ(CountParameters(*pyramid), 679409);
  M3vsNetOptions plain_options;
  plain_options.feature_net = FeatureNetKind::kPlain;
  M3vsNet plain(plain_options);
  EXPECT_EQ(CountParameters(*plain), 338129);  // MVSNet_pytorch's total
  EXPECT_EQ(CountParameters(*plain->cost_regularization), 298009);
}

TEST(M3vsNetTest, StateDictKeysAndShapesMatchTheRelease) {
  std::ifstream file(testing::SourceDir() / "tests/fixtures/model/released_state_dict_keys.txt");
  ASSERT_TRUE(file.good());
  std::map<std::string, std::string> expected;
  std::string line;
  while (std::getline(file, line)) {
    if (line.empty() || line[0] == '#') continue;
    std::istringstream is(line);
    std::string key, shape, dtype;
    is >> key >> shape >> dtype;
    expected[key] = shape + " " + dtype;
  }
  ASSERT_EQ(expected.size(), 140u);
  M3vsNet net;
  std::map<std::string, std::string> actual;
  for (const auto& [name, t] : GetStateDict(*net)) {
    std::string shape;
    for (int64_t i = 0; i < t.dim(); ++i) shape += (i ? "x" : "") + std::to_string(t.size(i));
    if (t.dim() == 0) shape = "scalar";
    actual[name] = shape + " " + (t.scalar_type() == at::kLong ? "int64" : "float32");
  }
  EXPECT_EQ(actual, expected);
}

TEST(M3vsNetTest, OutputShapesAndDtypes) {
  M3vsNetOptions options;
  options.return_prob_volume = true;
  M3vsNet net(options);
  net->eval();
  torch::NoGradGuard no_grad;
  auto in = MakeInputs(2, 3, 64, 96, 16);
  auto out = RunNet(net, in);
  EXPECT_EQ(out.depth.sizes(), (at::IntArrayRef{2, 16, 24}));
  EXPECT_EQ(out.refined_depth.sizes(), (at::IntArrayRef{2, 16, 24}));
  EXPECT_EQ(out.confidence.sizes(), (at::IntArrayRef{2, 16, 24}));
  EXPECT_EQ(out.normals.sizes(), (at::IntArrayRef{2, 3, 16, 24}));
  EXPECT_EQ(out.prob_volume.sizes(), (at::IntArrayRef{2, 16, 16, 24}));
  for (const auto& t :
       {out.depth, out.refined_depth, out.confidence, out.normals, out.prob_volume}) {
    EXPECT_EQ(t.scalar_type(), at::kFloat);
    EXPECT_TRUE(at::isfinite(t).all().item<bool>());
  }
  EXPECT_ALLCLOSE(out.prob_volume.sum(1), at::ones({2, 16, 24}), 1e-5, 1e-5);
  EXPECT_GE(out.depth.min().item<float>(), 2.0f);
  EXPECT_LE(out.depth.max().item<float>(), 4.0f);
  EXPECT_GE(out.confidence.min().item<float>(), 0.0f);
  EXPECT_LE(out.confidence.max().item<float>(), 1.0f + 1e-5f);
  // Feature networks: (B, 32, H/4, W/4).
  EXPECT_EQ(net->ExtractFeatures(in.images.select(1, 0)).sizes(), (at::IntArrayRef{2, 32, 16, 24}));
  M3vsNetOptions plain_options;
  plain_options.feature_net = FeatureNetKind::kPlain;
  plain_options.normal_depth = false;
  M3vsNet plain(plain_options);
  plain->eval();
  auto plain_out = RunNet(plain, in);
  EXPECT_EQ(plain_out.depth.sizes(), (at::IntArrayRef{2, 16, 24}));
  EXPECT_FALSE(plain_out.normals.defined());
  EXPECT_FALSE(plain_out.refined_depth.defined());
  EXPECT_FALSE(plain_out.prob_volume.defined());
}

TEST(M3vsNetTest, RejectsBadInputs) {
  M3vsNet net;
  net->eval();
  torch::NoGradGuard no_grad;
  auto bad_size = MakeInputs(1, 2, 48, 64, 8);
  EXPECT_THROW(RunNet(net, bad_size), InvalidArgument);
  auto bad_depth = MakeInputs(1, 2, 32, 64, 12);
  EXPECT_THROW(RunNet(net, bad_depth), InvalidArgument);
  auto one_view = MakeInputs(1, 1, 32, 64, 8);
  EXPECT_THROW(RunNet(net, one_view), InvalidArgument);
  auto in = MakeInputs(1, 2, 32, 64, 8);
  in.intrinsics = in.intrinsics.narrow(1, 0, 1);
  EXPECT_THROW(RunNet(net, in), InvalidArgument);
}

TEST(M3vsNetTest, OptionsRoundTripAndCheck) {
  M3vsNetOptions o;
  o.feature_net = FeatureNetKind::kPlain;
  o.normal_depth = false;
  o.alpha1 = 0.37;
  o.precision = Precision::kBFloat16;
  o.tile_size = 64;
  o.depth_chunk = 16;
  const auto parsed = M3vsNetOptions::Parse(o.ToString());
  EXPECT_EQ(parsed.ToString(), o.ToString());
  EXPECT_EQ(parsed.feature_net, FeatureNetKind::kPlain);
  EXPECT_DOUBLE_EQ(parsed.alpha1, 0.37);
  EXPECT_THROW(M3vsNetOptions::Parse("tile_size=12"), InvalidArgument);
  EXPECT_THROW(M3vsNetOptions::Parse("bogus=1"), InvalidArgument);
  EXPECT_THROW(M3vsNetOptions::Parse("normal_depth=yes"), InvalidArgument);
  EXPECT_THROW(M3vsNetOptions::Parse("feature_net=fpn"), InvalidArgument);
  M3vsNetOptions bad;
  bad.tile_margin = 16;
  EXPECT_THROW(bad.Check(), InvalidArgument);
}

TEST(M3vsNetTest, ReceptiveRadiusBoundsTheUNet) {
  CostRegNet net;
  RandomizeBatchNorm(*net);
  net->eval();
  torch::NoGradGuard no_grad;
  const int64_t w = 128, x = 64;
  auto volume = at::rand({1, 32, 8, 8, w});
  auto base = net->forward(volume);
  auto bumped = volume.clone();
  bumped.select(4, x).add_(10.0);  // perturb one column (all depths and rows)
  auto changed = (net->forward(bumped) - base).abs().amax({0, 1, 2}) > 0;  // (W,)
  auto idx = at::nonzero(changed).squeeze(1);
  ASSERT_GT(idx.numel(), 0);
  EXPECT_GE(idx.min().item<int64_t>(), x - CostRegNetImpl::kReceptiveRadius);
  EXPECT_LE(idx.max().item<int64_t>(), x + CostRegNetImpl::kReceptiveRadius);
  std::cout << "measured receptive extent " << idx.min().item<int64_t>() - x << " .. +"
            << idx.max().item<int64_t>() - x << "\n";
  EXPECT_GE(idx.max().item<int64_t>() - x, CostRegNetImpl::kReceptiveRadius - 8);  // tight
}

TEST(M3vsNetTest, TiledAndDepthChunkedInferenceEqualsWholeImage) {
  M3vsNet net;
  RandomizeBatchNorm(*net);
  net->eval();
  torch::NoGradGuard no_grad;
  auto in = MakeInputs(1, 3, 64, 640, 8);  // feature grid 16 x 160
  auto whole = RunNet(net, in);
  M3vsNetOptions tiled = net->options();
  tiled.tile_size = 32;
  tiled.tile_margin = 32;
  tiled.depth_chunk = 3;
  net->SetOptions(tiled);
  auto parts = RunNet(net, in);
  EXPECT_ALLCLOSE(parts.depth, whole.depth, 1e-5, 1e-4);
  EXPECT_ALLCLOSE(parts.confidence, whole.confidence, 1e-4, 1e-5);
  EXPECT_ALLCLOSE(parts.refined_depth, whole.refined_depth, 1e-5, 1e-4);
}

// conv0 and prob on depth slabs with halo planes give the U-Net's logits of the whole volume.
TEST(M3vsNetTest, UNetOnDepthSlabsEqualsWholeVolume) {
  CostRegNet unet;
  RandomizeBatchNorm(*unet);
  unet->eval();
  torch::NoGradGuard no_grad;
  auto volume = at::rand({1, 32, 16, 8, 16});
  auto whole = unet->forward(volume);
  for (int64_t slab : {1, 2, 5, 8, 15, 16}) {
    std::vector<int64_t> built(16, 0);
    auto planes = [&](int64_t d0, const at::Tensor& out) {
      for (int64_t i = 0; i < out.size(2); ++i) ++built.at(d0 + i);
      out.copy_(volume.narrow(2, d0, out.size(2)));
    };
    EXPECT_ALLCLOSE(
        unet->ForwardInSlabs(planes, volume.sizes(), volume.options(), slab), whole, 1e-5, 1e-5)
        << slab;
    // Each plane is built once: the halo planes are moved from slab to slab.
    EXPECT_EQ(built, std::vector<int64_t>(16, 1)) << slab;
  }
  EXPECT_THROW(unet->ForwardInSlabs({}, {1, 16, 16, 8, 16}, volume.options(), 4), InvalidArgument);
}

TEST(M3vsNetTest, DepthChunkedCostVolumeEqualsWhole) {
  torch::NoGradGuard no_grad;
  auto in = MakeInputs(1, 3, 64, 64, 16);
  auto features = at::rand({1, 3, 32, 16, 16});
  auto k4 = in.intrinsics / 4;
  k4.select(-2, 2).fill_(0);
  k4.select(-1, 2).select(-1, 2).fill_(1);
  auto whole = VarianceCostVolume(features, k4, in.extrinsics, in.depth_values);
  CostVolumeOptions chunked;
  chunked.depth_chunk = 5;
  EXPECT_ALLCLOSE(
      VarianceCostVolume(features, k4, in.extrinsics, in.depth_values, chunked), whole, 1e-6, 1e-6);
  // Differentiable path gives the same values.
  torch::AutoGradMode grad(true);
  EXPECT_ALLCLOSE(
      VarianceCostVolume(features, k4, in.extrinsics, in.depth_values), whole, 1e-5, 1e-6);
  // Variance of identical views is 0 for the reference-only (identity camera) case.
  auto same = features.select(1, 0).unsqueeze(1).expand({1, 3, 32, 16, 16});
  auto id_e = at::eye(4).view({1, 1, 4, 4}).expand({1, 3, 4, 4});
  auto zero = VarianceCostVolume(same, k4, id_e, in.depth_values);
  EXPECT_LT(zero.abs().max().item<float>(), 1e-5f);
}

// The views run as one batch with per-view BatchNorm: the same features, gradients and running
// statistics as the release's loop over views, for both feature nets, in training and eval.
TEST(M3vsNetTest, BatchedViewsEqualTheLoopOverViews) {
  for (auto kind : {FeatureNetKind::kRelease, FeatureNetKind::kPlain, FeatureNetKind::kPaper}) {
    M3vsNetOptions o;
    o.feature_net = kind;
    torch::manual_seed(5);
    M3vsNet batched(o);
    torch::manual_seed(5);
    M3vsNet looped(o);
    auto in = MakeInputs(2, 3, 64, 96, 8);
    for (bool training : {true, false}) {
      batched->train(training);
      looped->train(training);
      auto x = in.images.clone().requires_grad_();
      auto y = in.images.clone().requires_grad_();
      auto got = batched->ViewFeatures(x);
      std::vector<at::Tensor> views;
      for (int64_t i = 0; i < 3; ++i) views.push_back(looped->ExtractFeatures(y.select(1, i)));
      auto want = at::stack(views, 1);
      EXPECT_ALLCLOSE(got, want, 1e-5, 1e-5) << ToString(kind) << training;
      auto upstream = at::randn(want.sizes());
      (got * upstream).sum().backward();
      (want * upstream).sum().backward();
      EXPECT_ALLCLOSE(x.grad(), y.grad(), 1e-4, 1e-5) << ToString(kind) << training;
    }
    auto a = batched->named_buffers(), b = looped->named_buffers();
    int64_t compared = 0;
    for (const auto& item : a) {
      EXPECT_ALLCLOSE(item.value(), b[item.key()], 1e-5, 1e-6) << item.key();
      ++compared;
    }
    EXPECT_GT(compared, 10);
  }
}

// Records the stage events as "+name" / "-name".
class RecordingObserver : public StageObserver {
 public:
  void OnStageBegin(Stage stage) override { events.push_back("+" + ToString(stage)); }
  void OnStageEnd(Stage stage) override { events.push_back("-" + ToString(stage)); }
  std::vector<std::string> events;
};

// Every cost-volume build is reported inside the regularisation: one per depth slab in
// inference, one whole volume otherwise; observing changes no value.
TEST(M3vsNetTest, StageObserverSeesEveryCostVolumeBuild) {
  auto in = MakeInputs(1, 3, 64, 64, 16);
  auto features = at::rand({1, 3, 32, 16, 16});
  auto k4 = in.intrinsics / 4;
  k4.select(-2, 2).fill_(0);
  k4.select(-1, 2).select(-1, 2).fill_(1);
  M3vsNetOptions o;
  o.depth_chunk = 5;
  M3vsNet net(o);
  net->eval();
  RecordingObserver observer;
  torch::NoGradGuard no_grad;
  auto plain = net->RegularizedLogits(features, k4, in.extrinsics, in.depth_values);
  net->SetStageObserver(&observer);
  auto observed = net->RegularizedLogits(features, k4, in.extrinsics, in.depth_values);
  EXPECT_TRUE(at::equal(observed, plain));
  // Slabs of 5, 5, 5 and 1 planes: the first builds its planes and the next one, the others
  // take their two halo planes from the slab before; the last has nothing left to build.
  const std::vector<std::string> build = {"+cost_volume", "-cost_volume"};
  std::vector<std::string> want = {"+regularization"};
  for (int i = 0; i < 3; ++i) want.insert(want.end(), build.begin(), build.end());
  want.push_back("-regularization");
  EXPECT_EQ(observer.events, want);
  observer.events.clear();
  torch::AutoGradMode grad(true);  // not inference: the whole volume at once
  net->RegularizedLogits(features, k4, in.extrinsics, in.depth_values);
  EXPECT_EQ(observer.events,
            (std::vector<std::string>{
                "+regularization", "+cost_volume", "-cost_volume", "-regularization"}));
}

// forward() reports its stages in order and gives the same outputs with and without observer.
TEST(M3vsNetTest, StageObserverSeesTheForwardStagesInOrder) {
  auto in = MakeInputs(1, 3, 64, 64, 16);
  M3vsNet net;
  net->eval();
  c10::InferenceMode inference;
  auto plain = RunNet(net, in);
  RecordingObserver observer;
  net->SetStageObserver(&observer);
  EXPECT_EQ(net->stage_observer(), &observer);
  auto observed = RunNet(net, in);
  net->SetStageObserver(nullptr);
  EXPECT_TRUE(at::equal(observed.depth, plain.depth));
  EXPECT_TRUE(at::equal(observed.refined_depth, plain.refined_depth));
  EXPECT_TRUE(at::equal(observed.confidence, plain.confidence));
  EXPECT_EQ(observer.events,
            (std::vector<std::string>{"+features",
                                      "-features",
                                      "+regularization",
                                      "+cost_volume",
                                      "-cost_volume",
                                      "-regularization",
                                      "+head",
                                      "-head",
                                      "+normal_depth",
                                      "-normal_depth"}));
  RunNet(net, in);  // removed: nothing more recorded
  EXPECT_EQ(observer.events.size(), 10u);
}

TEST(M3vsNetTest, TrainingForwardBackwardReachesAllLayers) {
  M3vsNet net;
  net->train();
  auto in = MakeInputs(1, 2, 64, 64, 16);  // the U-Net's 1/8 level must hold > 1 value
  auto out = RunNet(net, in);
  (out.depth.mean() + out.refined_depth.mean()).backward();
  int64_t with_grad = 0, total = 0;
  for (const auto& p : net->parameters()) {
    ++total;
    if (p.grad().defined() && p.grad().abs().sum().item<double>() > 0) ++with_grad;
  }
  EXPECT_EQ(with_grad, total);
}

TEST(M3vsNetTest, BFloat16InferenceIsCloseToFloat32) {
  M3vsNet net;
  RandomizeBatchNorm(*net);
  net->eval();
  torch::NoGradGuard no_grad;
  auto in = MakeInputs(1, 3, 64, 64, 8);
  auto fp32 = RunNet(net, in);
  auto o = net->options();
  o.precision = Precision::kBFloat16;
  net->SetOptions(o);
  auto bf16 = RunNet(net, in);
  EXPECT_EQ(bf16.depth.scalar_type(), at::kFloat);
  // bf16 has 8 mantissa bits: allow 2% of the depth range.
  EXPECT_LT((bf16.depth - fp32.depth).abs().max().item<float>(), 0.04f);
}

// bf16 training: bf16 compute, float32 master weights. The gradients are float32, reach every
// parameter, agree with float32 training to bf16 accuracy, and the float32 BatchNorm running
// statistics are updated.
TEST(M3vsNetTest, BFloat16TrainingKeepsFloat32MasterWeightsAndGradients) {
  auto in = MakeInputs(1, 3, 64, 64, 16);
  auto gradients = [&](Precision precision, M3vsNet& net) {
    auto o = net->options();
    o.precision = precision;
    net->SetOptions(o);
    net->train();
    net->zero_grad();
    auto out = RunNet(net, in);
    (out.depth.mean() + out.refined_depth.mean()).backward();
    std::vector<at::Tensor> g;
    for (const auto& item : net->named_parameters()) {
      const auto& p = item.value();
      EXPECT_EQ(p.scalar_type(), at::kFloat);
      EXPECT_TRUE(p.grad().defined()) << item.key();
      // The softmax over depth cancels the last bias exactly: its gradient is rounding noise.
      if (p.grad().defined() && item.key() != "cost_regularization.prob.bias") {
        g.push_back(p.grad().flatten());
      }
    }
    return at::cat(g);
  };
  M3vsNet net;
  auto state = GetStateDict(*net);
  for (auto& [name, t] : state) t = t.detach().clone();
  auto fp32 = gradients(Precision::kFloat32, net);
  // Same weights and statistics for the bf16 run (the fp32 run moved the running statistics).
  M3vsNet net_bf16;
  LoadStateDict(*net_bf16, state);
  auto running_mean = [&] {
    for (auto& [name, t] : GetStateDict(*net_bf16))
      if (name == "cost_regularization.conv0.bn.running_mean") return t.clone();
    return at::Tensor();
  };
  auto mean_before = running_mean();
  ASSERT_TRUE(mean_before.defined());
  auto bf16 = gradients(Precision::kBFloat16, net_bf16);
  EXPECT_EQ(bf16.scalar_type(), at::kFloat);
  EXPECT_TRUE(bf16.isfinite().all().item<bool>());
  const double cosine = (fp32 * bf16).sum().item<double>() /
                        (fp32.norm().item<double>() * bf16.norm().item<double>());
  // Measured 0.90 for this random network: rounding grows through ~30 bf16 layers (the U-Net's
  // last layers agree to 0.9999); a detached or mis-cast gradient would give ~0.
  EXPECT_GT(cosine, 0.8);
  EXPECT_FALSE(at::equal(running_mean(), mean_before));
}

TEST(M3vsNetTest, Float16IsRefusedOnTheCpu) {
  EXPECT_EQ(ParsePrecision("fp16"), Precision::kFloat16);
  EXPECT_EQ(ToString(Precision::kFloat16), "fp16");
  EXPECT_EQ(UNetDtype(Precision::kFloat16), at::kHalf);
  EXPECT_THROW(ParsePrecision("half"), InvalidArgument);
  M3vsNetOptions o;
  o.precision = Precision::kFloat16;
  M3vsNet net(o);
  net->eval();
  torch::NoGradGuard no_grad;
  EXPECT_THROW(RunNet(net, MakeInputs(1, 2, 32, 32, 8)), InvalidArgument);
}

TEST(M3vsNetTest, Float16OnCudaIsCloseToFloat32) {
  if (!testing::CudaAvailable()) GTEST_SKIP() << "no CUDA device";
  M3vsNet net;
  RandomizeBatchNorm(*net);
  net->eval();
  net->to(at::kCUDA);
  torch::NoGradGuard no_grad;
  const Inputs in = MakeInputs(1, 3, 64, 64, 8).To(at::kCUDA);
  auto fp32 = RunNet(net, in);
  auto o = net->options();
  o.precision = Precision::kFloat16;
  net->SetOptions(o);
  auto fp16 = RunNet(net, in);
  EXPECT_EQ(fp16.depth.scalar_type(), at::kFloat);
  EXPECT_LT((fp16.depth - fp32.depth).abs().max().item<float>(), 0.04f);
}

TEST(M3vsNetTest, CudaMatchesCpu) {
  if (!testing::CudaAvailable()) GTEST_SKIP() << "no CUDA device";
  M3vsNet net;
  RandomizeBatchNorm(*net);
  net->eval();
  torch::NoGradGuard no_grad;
  auto in = MakeInputs(1, 3, 64, 96, 16);
  auto cpu = RunNet(net, in);
  net->to(at::kCUDA);
  auto gpu = RunNet(net, in.To(at::kCUDA));
  EXPECT_ALLCLOSE(gpu.depth.cpu(), cpu.depth, 1e-4, 1e-3);
  EXPECT_ALLCLOSE(gpu.confidence.cpu(), cpu.confidence, 1e-3, 1e-3);
  EXPECT_ALLCLOSE(gpu.normals.cpu(), cpu.normals, 1e-3, 1e-3);
}

}  // namespace
}  // namespace m3vs::model
