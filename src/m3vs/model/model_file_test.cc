#include "m3vs/model/model_file.h"

#include <ATen/ATen.h>
#include <gtest/gtest.h>
#include <torch/csrc/autograd/grad_mode.h>
#include <torch/serialize/output-archive.h>

#include <fstream>
#include <random>
#include <string>

#include "m3vs/model/checkpoint.h"
#include "m3vs/util/errors.h"

#include "tests/testing.h"

namespace m3vs::model {
namespace {

namespace fs = std::filesystem;

// Seeded random weights, so that a loader that kept a fresh model's initialisation would fail.
M3vsNet RandomNet(const M3vsNetOptions& options, uint64_t seed) {
  at::manual_seed(seed);
  M3vsNet net(options);
  torch::NoGradGuard no_grad;
  for (auto& [name, t] : GetStateDict(*net)) {
    if (t.is_floating_point()) t.uniform_(0.5, 1.5);
  }
  return net;
}

void ExpectSameWeights(M3vsNet& a, M3vsNet& b) {
  const StateDict x = GetStateDict(*a), y = GetStateDict(*b);
  ASSERT_EQ(x.size(), y.size());
  for (size_t i = 0; i < x.size(); ++i) {
    EXPECT_EQ(x[i].first, y[i].first);
    EXPECT_TRUE(at::equal(x[i].second, y[i].second)) << x[i].first;
  }
}

// The layout train::SaveCheckpoint writes (train/checkpoint.cc; the model layer cannot call it):
// the train_test checks the real writer's files through LoadAnyModel too.
void WriteTrainingCheckpoint(const fs::path& path, M3vsNet& net, int64_t version = 1) {
  torch::serialize::OutputArchive root, model_ar, optim_ar;
  net->save(model_ar);
  root.write("model", model_ar);
  root.write("optimizer", optim_ar);
  root.write("m3vs_format", c10::IValue(version));
  root.write("model_options", c10::IValue(net->options().ToString()));
  root.save_to(path.string());
}

std::string ReadBytes(const fs::path& path) {
  std::ifstream in(path, std::ios::binary);
  return std::string(std::istreambuf_iterator<char>(in), {});
}

void WriteBytes(const fs::path& path, const std::string& bytes) {
  std::ofstream(path, std::ios::binary) << bytes;
}

TEST(ModelFile, EachFormatIsDetectedAndLoadsItsWeights) {
  const fs::path dir = testing::CreateTestDir();
  M3vsNetOptions plain;
  plain.feature_net = FeatureNetKind::kPlain;
  plain.alpha1 = 0.25;
  M3vsNet a = RandomNet(plain, 1);
  SaveCheckpoint(dir / "model.m3vs", a);
  WriteTrainingCheckpoint(dir / "step_00000001.ckpt", a);
  M3vsNet c = RandomNet(M3vsNetOptions{}, 2);
  WriteStateDict(dir / "sd.pt", GetStateDict(*c));

  EXPECT_EQ(DetectModelFileFormat(dir / "model.m3vs"), ModelFileFormat::kModelCheckpoint);
  EXPECT_EQ(DetectModelFileFormat(dir / "step_00000001.ckpt"),
            ModelFileFormat::kTrainingCheckpoint);
  EXPECT_EQ(DetectModelFileFormat(dir / "sd.pt"), ModelFileFormat::kStateDict);
  // The shipped model is a model checkpoint.
  const fs::path shipped = testing::SourceDir() / "models" / "m3vs-real.ckpt";
  if (fs::exists(shipped)) {
    EXPECT_EQ(DetectModelFileFormat(shipped), ModelFileFormat::kModelCheckpoint);
  }

  // Options from the file (model checkpoint), from the training state over the fallback's
  // runtime knobs (training checkpoint), or the fallback (state dict).
  M3vsNetOptions fallback;
  fallback.tile_size = 64;
  M3vsNet from_model = LoadAnyModel(dir / "model.m3vs", fallback);
  EXPECT_EQ(from_model->options().ToString(), plain.ToString());
  ExpectSameWeights(a, from_model);
  M3vsNet from_training = LoadAnyModel(dir / "step_00000001.ckpt", fallback);
  EXPECT_EQ(from_training->options().feature_net, FeatureNetKind::kPlain);
  EXPECT_EQ(from_training->options().alpha1, 0.25);
  EXPECT_EQ(from_training->options().tile_size, 64);
  ExpectSameWeights(a, from_training);
  M3vsNet from_dict = LoadAnyModel(dir / "sd.pt", fallback);
  EXPECT_EQ(from_dict->options().ToString(), fallback.ToString());
  ExpectSameWeights(c, from_dict);
  for (M3vsNet* net : {&from_model, &from_training, &from_dict}) {
    EXPECT_FALSE((*net)->is_training());
  }
}

TEST(ModelFile, BadFilesAreCheckpointErrorsNamingThePath) {
  const fs::path dir = testing::CreateTestDir();
  M3vsNet net = RandomNet(M3vsNetOptions{}, 3);
  SaveCheckpoint(dir / "model.m3vs", net);
  WriteTrainingCheckpoint(dir / "train.ckpt", net);
  WriteStateDict(dir / "sd.pt", GetStateDict(*net));
  std::mt19937 rng(7);
  std::string noise(4096, '\0');
  for (char& ch : noise) ch = static_cast<char>(rng());
  WriteBytes(dir / "random.bin", noise);
  WriteBytes(dir / "empty.bin", "");
  WriteBytes(dir / "zip_noise.bin", "PK\x03\x04" + noise);
  for (const char* name : {"model.m3vs", "train.ckpt", "sd.pt"}) {
    const std::string bytes = ReadBytes(dir / name);
    WriteBytes(dir / (std::string("trunc_") + name), bytes.substr(0, bytes.size() / 2));
  }
  WriteTrainingCheckpoint(dir / "future.ckpt", net, /*version=*/2);
  torch::serialize::OutputArchive other;  // an archive of neither kind
  other.write("something", c10::IValue(int64_t{1}));
  other.save_to((dir / "other.pt").string());
  WriteStateDict(dir / "wrong_net.pt",
                 GetStateDict(*RandomNet(M3vsNetOptions{FeatureNetKind::kPlain}, 4)));

  for (const char* name : {"random.bin",
                           "empty.bin",
                           "zip_noise.bin",
                           "trunc_model.m3vs",
                           "trunc_train.ckpt",
                           "trunc_sd.pt",
                           "other.pt"}) {
    const fs::path path = dir / name;
    try {
      DetectModelFileFormat(path);
      ADD_FAILURE() << name << ": detected";
    } catch (const CheckpointError& e) {
      EXPECT_NE(std::string(e.what()).find(path.string()), std::string::npos) << e.what();
    }
    EXPECT_THROW(LoadAnyModel(path), CheckpointError) << name;
  }
  for (const char* name : {"future.ckpt", "wrong_net.pt"}) {
    const fs::path path = dir / name;
    try {
      LoadAnyModel(path);
      ADD_FAILURE() << name << ": loaded";
    } catch (const CheckpointError& e) {
      EXPECT_NE(std::string(e.what()).find(path.string()), std::string::npos) << e.what();
    }
  }
  EXPECT_THROW(DetectModelFileFormat(dir / "missing.pt"), IoError);
  EXPECT_THROW(LoadAnyModel(dir / "missing.pt"), IoError);
}

// A training checkpoint's weights are checked tensor by tensor against the rebuilt model.
TEST(ModelFile, TrainingCheckpointWithOtherShapesIsRejected) {
  const fs::path dir = testing::CreateTestDir();
  M3vsNet net = RandomNet(M3vsNetOptions{}, 5);
  WriteTrainingCheckpoint(dir / "train.ckpt", net);
  torch::serialize::InputArchive archive;
  archive.load_from((dir / "train.ckpt").string());
  torch::serialize::InputArchive weights;
  ASSERT_TRUE(archive.try_read("model", weights));
  M3vsNetOptions plain;
  plain.feature_net = FeatureNetKind::kPlain;
  M3vsNet other(plain);
  EXPECT_THROW(LoadModuleWeights(*other, weights, dir / "train.ckpt"), CheckpointError);
  M3vsNet same;
  LoadModuleWeights(*same, weights, dir / "train.ckpt");
  ExpectSameWeights(net, same);
}

// A state dict whose tensor claims more elements than its storage holds (LibTorch's unpickler
// takes sizes as they are): refused, naming the tensor, instead of read out of bounds.
TEST(ModelFile, TensorOutsideItsStorageIsRejected) {
  const fs::path dir = testing::CreateTestDir();
  M3vsNet net = RandomNet(M3vsNetOptions{}, 6);
  StateDict sd = GetStateDict(*net);
  ASSERT_FALSE(sd.empty());
  const at::Tensor whole = sd[0].second.detach().clone();
  at::Tensor small = whole.flatten().narrow(0, 0, 2).clone();  // a 2-element storage
  small.unsafeGetTensorImpl()->set_sizes_contiguous(whole.sizes());
  sd[0].second = small;
  WriteStateDict(dir / "outside.pt", sd);
  try {
    LoadAnyModel(dir / "outside.pt");
    ADD_FAILURE() << "loaded";
  } catch (const CheckpointError& e) {
    EXPECT_NE(std::string(e.what()).find(sd[0].first), std::string::npos) << e.what();
    EXPECT_NE(std::string(e.what()).find("outside its 8-byte storage"), std::string::npos)
        << e.what();
  }
  EXPECT_NO_THROW(CheckTensorStorage(dir, "whole", whole));
  EXPECT_THROW(CheckTensorStorage(dir, "small", small), CheckpointError);
}

// The fuzzer's findings (fuzz/regressions/checkpoint/, docs/reliability.md "Fuzzing"): each is a
// CheckpointError naming the file, never another exception or a crash.
TEST(ModelFile, FuzzRegressionsAreCheckpointErrors) {
  const fs::path regressions = testing::SourceDir() / "fuzz" / "regressions" / "checkpoint";
  ASSERT_TRUE(fs::is_directory(regressions));
  int files = 0;
  for (const auto& entry : fs::directory_iterator(regressions)) {
    const fs::path path = entry.path();
    ++files;
    try {
      LoadAnyModel(path);
      ADD_FAILURE() << path << ": loaded";
    } catch (const CheckpointError& e) {
      EXPECT_NE(std::string(e.what()).find(path.string()), std::string::npos) << e.what();
      EXPECT_EQ(std::string(e.what()).find("frame #"), std::string::npos) << e.what();
    }
    EXPECT_THROW(DetectModelFileFormat(path), CheckpointError) << path;
    // The direct readers of checkpoint.h run the same checks before LibTorch parses the file.
    EXPECT_THROW(LoadCheckpoint(path), CheckpointError) << path;
    EXPECT_THROW(ReadStateDict(path), CheckpointError) << path;
    EXPECT_THROW(ReadCheckpointProvenance(path), CheckpointError) << path;
  }
  EXPECT_GT(files, 0);
}

}  // namespace
}  // namespace m3vs::model
