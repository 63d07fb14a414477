#include "m3vs/loss/vgg16.h"

#include <ATen/ATen.h>
#include <gtest/gtest.h>
#include <torch/serialize.h>

#include <cmath>
#include <cstdlib>
#include <fstream>
#include <map>

#include "m3vs/util/errors.h"
#include "m3vs/util/file_utils.h"

#include "tests/testing.h"

namespace m3vs::loss {
namespace {

namespace fs = std::filesystem;

// torchvision vgg16().features: the convolutions sit at these indices.
const std::vector<int> kConvIndices = {0, 2, 5, 7, 10, 12, 14, 17, 19, 21, 24, 26, 28};

std::map<std::string, at::Tensor> Params(Vgg16& vgg) {
  std::map<std::string, at::Tensor> out;
  for (const auto& p : vgg->named_parameters()) out[p.key()] = p.value();
  return out;
}

void SaveDict(const std::map<std::string, at::Tensor>& tensors, const fs::path& path) {
  c10::Dict<std::string, at::Tensor> dict;
  for (const auto& [k, v] : tensors) dict.insert(k, v.detach().clone());
  const auto bytes = torch::pickle_save(c10::IValue(dict));
  WriteStreamAtomically(path, [&](std::ostream& os) { os.write(bytes.data(), bytes.size()); });
}

std::map<std::string, at::Tensor> LoadDict(const fs::path& path) {
  const std::string s = ReadFileToString(path);
  const auto value = torch::pickle_load(std::vector<char>(s.begin(), s.end()));
  std::map<std::string, at::Tensor> out;
  for (const auto& e : value.toGenericDict()) out[e.key().toStringRef()] = e.value().toTensor();
  return out;
}

TEST(Vgg16, HasTorchvisionParameterNamesAndSeededRandomWeights) {
  Vgg16 a(1);
  Vgg16 b(1);
  Vgg16 c(2);
  const auto pa = Params(a);
  std::vector<std::string> expected;
  for (int i : kConvIndices) {
    expected.push_back("features." + std::to_string(i) + ".bias");
    expected.push_back("features." + std::to_string(i) + ".weight");
  }
  std::sort(expected.begin(), expected.end());
  std::vector<std::string> names;
  for (const auto& [k, v] : pa) names.push_back(k);
  EXPECT_EQ(names, expected);
  EXPECT_EQ(pa.at("features.28.weight").sizes(), (at::IntArrayRef{512, 512, 3, 3}));
  const auto pb = Params(b);
  const auto pc = Params(c);
  EXPECT_TRUE(at::equal(pa.at("features.0.weight"), pb.at("features.0.weight")));
  EXPECT_FALSE(at::equal(pa.at("features.0.weight"), pc.at("features.0.weight")));
  EXPECT_EQ(a->source(), "random(seed=1)");
  EXPECT_TRUE(a->is_random());
  // Kaiming fan_out: std = sqrt(2 / (64 * 9)) for the first convolution.
  EXPECT_NEAR(pa.at("features.0.weight").std().item<double>(), std::sqrt(2.0 / 576), 0.01);
}

TEST(Vgg16, MaxPool2x2EqualsAtenMaxPool) {
  torch::NoGradGuard no_grad;
  for (auto dtype : {at::kFloat, at::kBFloat16}) {
    for (auto shape : {std::vector<int64_t>{2, 3, 8, 10}, std::vector<int64_t>{1, 2, 7, 9}}) {
      auto x = at::randn(shape).to(dtype);
      x.view(-1)[3] = std::nanf("");  // propagated as max_pool2d does
      EXPECT_TRUE(at::equal(MaxPool2x2(x).nan_to_num(-7),
                            at::max_pool2d(x, {2, 2}, {2, 2}).nan_to_num(-7)));
    }
  }
  torch::AutoGradMode grad(true);
  auto x = at::randn({1, 2, 4, 4}).requires_grad_();
  MaxPool2x2(x).sum().backward();  // ATen's max_pool2d under autograd: one 1 per window
  EXPECT_DOUBLE_EQ(x.grad().sum().item<double>(), 8.0);
}

TEST(Vgg16, ReturnsTheRequestedLayersInOrderWithTheirStrides) {
  Vgg16 vgg = MakeVgg16(std::nullopt, 0);
  for (const auto& p : vgg->parameters()) EXPECT_FALSE(p.requires_grad());
  const auto x = at::rand({2, 3, 32, 48});
  const auto out = vgg->forward(x, {22, 8, 29, 15});
  ASSERT_EQ(out.size(), 4u);
  EXPECT_EQ(out[0].sizes(), (at::IntArrayRef{2, 512, 4, 6}));
  EXPECT_EQ(out[1].sizes(), (at::IntArrayRef{2, 128, 16, 24}));
  EXPECT_EQ(out[2].sizes(), (at::IntArrayRef{2, 512, 2, 3}));
  EXPECT_EQ(out[3].sizes(), (at::IntArrayRef{2, 256, 8, 12}));
  EXPECT_GE(out[1].min().item<double>(), 0.0);  // post-ReLU
  EXPECT_THROW(vgg->forward(x, {7}), InvalidArgument);
  EXPECT_THROW(vgg->forward(at::rand({1, 3, 30, 48}), {29}), InvalidArgument);

  // ComputeVggFeatures: per-view maps, independent of the chunking.
  const auto images = at::rand({1, 3, 3, 32, 32});
  const auto f1 = ComputeVggFeatures(vgg, images, {15, 8, 15}, 1);
  const auto f4 = ComputeVggFeatures(vgg, images, {8, 15}, 4);
  EXPECT_EQ(f1.layers, (std::vector<int>{8, 15}));
  EXPECT_EQ(f1.Get(15).sizes(), (at::IntArrayRef{1, 3, 256, 8, 8}));
  // oneDNN's Winograd tiles round differently for other batch sizes (vgg16_winograd.h).
  EXPECT_ALLCLOSE(f1.Get(8), f4.Get(8), 1e-4, 1e-5);
  EXPECT_ALLCLOSE(
      f1.Get(15).select(1, 2), vgg->forward(images[0].narrow(0, 2, 1), {15})[0], 1e-4, 1e-5);
  EXPECT_THROW(f1.Get(22), InvalidArgument);
}

TEST(Vgg16, LoadsPlainDictsWithOrWithoutPrefixAndIgnoresTheClassifier) {
  const auto dir = testing::CreateTestDir();
  Vgg16 source(7);
  // One file mixing every accepted key form: "features.N.*", bare "N.*", "module.features.N.*",
  // plus classifier tensors that must be ignored.
  std::map<std::string, at::Tensor> tensors;
  int i = 0;
  for (const auto& [k, v] : Params(source)) {
    const std::string bare = k.substr(std::string("features.").size());
    tensors[i % 3 == 0 ? k : i % 3 == 1 ? bare : "module." + k] = v;
    ++i;
  }
  tensors["classifier.0.weight"] = at::rand({4, 3});
  tensors["module.classifier.6.bias"] = at::rand({2});
  SaveDict(tensors, dir / "mixed.pt");
  Vgg16 vgg(0);
  vgg->LoadWeights(dir / "mixed.pt");
  EXPECT_FALSE(vgg->is_random());
  EXPECT_EQ(vgg->source(), "torchvision:" + (dir / "mixed.pt").string());
  const auto loaded = Params(vgg);
  for (const auto& [k, v] : Params(source)) EXPECT_TRUE(at::equal(loaded.at(k), v)) << k;
}

TEST(Vgg16, RejectsBrokenWeightFilesWithCheckpointError) {
  const auto dir = testing::CreateTestDir();
  // Small dicts: LoadWeights checks shapes as it goes and reports missing keys at the end.
  SaveDict({{"features.0.weight", at::zeros({64, 3, 3, 3})}, {"features.0.bias", at::zeros({64})}},
           dir / "missing.pt");
  SaveDict({{"features.0.weight", at::zeros({64, 3, 5, 5})}}, dir / "shape.pt");
  SaveDict({{"features.31.weight", at::zeros({3})}}, dir / "extra.pt");
  {
    const auto bytes = torch::pickle_save(c10::IValue(at::zeros({3})));
    std::ofstream(dir / "tensor.pt", std::ios::binary).write(bytes.data(), bytes.size());
  }
  std::ofstream(dir / "garbage.pt") << "this is not a checkpoint";
  Vgg16 vgg(0);
  const auto message = [&](const char* name) -> std::string {
    try {
      vgg->LoadWeights(dir / name);
    } catch (const CheckpointError& e) {
      return e.what();
    }
    return "no CheckpointError";
  };
  EXPECT_NE(message("missing.pt").find("missing 24 keys (first: features.2.weight)"),
            std::string::npos)
      << message("missing.pt");
  EXPECT_NE(message("shape.pt").find("features.0.weight has shape [64, 3, 5, 5]"),
            std::string::npos)
      << message("shape.pt");
  EXPECT_NE(message("extra.pt").find("unexpected 1 keys (first: 31.weight)"), std::string::npos)
      << message("extra.pt");
  EXPECT_NE(message("tensor.pt").find("expected a dict"), std::string::npos)
      << message("tensor.pt");
  EXPECT_NE(message("garbage.pt").find("not a torch.save file"), std::string::npos)
      << message("garbage.pt");
  EXPECT_THROW(vgg->LoadWeights(dir / "does_not_exist.pt"), IoError);
  EXPECT_THROW(MakeVgg16(dir / "shape.pt"), CheckpointError);
  EXPECT_TRUE(vgg->is_random());  // failed loads leave the source untouched
}

// Fixtures from tools/vgg16_reference.py and tools/export_vgg16.py, made once per process
// (one test uses them, so ctest runs Python once); unavailable if there is no torchvision.
struct PythonFixture {
  fs::path dir;
  bool available = false;
  std::string error;  // set when python with torchvision ran but the scripts failed
};

const PythonFixture& GetPythonFixture() {
  static const PythonFixture fixture = [] {
    PythonFixture f;
    if (std::system("/usr/bin/python3 -c 'import torch, torchvision' >/dev/null 2>&1") != 0) {
      return f;
    }
    f.available = true;
    const char* tmp = std::getenv("TMPDIR");
    f.dir = fs::path(tmp ? tmp : "/tmp") / "m3vs_test" / "Vgg16CrossCheck.fixture";
    fs::remove_all(f.dir);
    fs::create_directories(f.dir);
    const auto tools = testing::SourceDir() / "tools";
    const std::string log = (f.dir / "python.log").string();
    const std::string cmd = "/usr/bin/python3 -B " + (tools / "vgg16_reference.py").string() + " " +
                            f.dir.string() + " 5 >" + log + " 2>&1";
    if (std::system(cmd.c_str()) != 0) f.error = "python failed: " + ReadFileToString(log);
    return f;
  }();
  return fixture;
}

TEST(Vgg16CrossCheck, ExportedWeightsMatchTorchvisionOutputs) {
  const auto& f = GetPythonFixture();
  if (!f.available) GTEST_SKIP() << "/usr/bin/python3 has no torchvision";
  ASSERT_TRUE(f.error.empty()) << f.error;
  Vgg16 vgg = MakeVgg16(f.dir / "exported.pt");
  const auto ref = LoadDict(f.dir / "reference.pt");
  const auto out = vgg->forward(ref.at("input"), {8, 15, 22, 29});
  EXPECT_ALLCLOSE(out[0], ref.at("out8"), 1e-4, 1e-4);
  EXPECT_ALLCLOSE(out[1], ref.at("out15"), 1e-4, 1e-4);
  EXPECT_ALLCLOSE(out[2], ref.at("out22"), 1e-4, 1e-4);
  EXPECT_ALLCLOSE(out[3], ref.at("out29"), 1e-4, 1e-4);
  EXPECT_GT(ref.at("out22").abs().max().item<double>(), 0.1);  // not a trivial all-zero case

  // The exporter wrote exactly the 26 prefixed float32 feature tensors (from the unprefixed
  // OrderedDict that model.features.state_dict() gives).
  const auto exported = LoadDict(f.dir / "exported.pt");
  EXPECT_EQ(exported.size(), 26u);
  for (int i : kConvIndices) {
    EXPECT_EQ(exported.count("features." + std::to_string(i) + ".weight"), 1u) << i;
    EXPECT_EQ(exported.count("features." + std::to_string(i) + ".bias"), 1u) << i;
  }
  EXPECT_EQ(exported.at("features.0.weight").scalar_type(), at::kFloat);
}

}  // namespace
}  // namespace m3vs::loss
