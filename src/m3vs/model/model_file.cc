#include "m3vs/model/model_file.h"

#include <ATen/core/ivalue.h>
#include <caffe2/serialize/inline_container.h>
#include <torch/csrc/autograd/grad_mode.h>

#include <array>
#include <cstring>
#include <fstream>
#include <sstream>

#include "m3vs/model/checkpoint.h"
#include "m3vs/util/errors.h"
#include "m3vs/util/file_utils.h"

namespace m3vs::model {
namespace {

namespace fs = std::filesystem;

constexpr const char* kModelOptionsKey = "m3vs_options";        // model::SaveCheckpoint
constexpr const char* kTrainFormatKey = "m3vs_format";          // train::SaveCheckpoint
constexpr const char* kTrainModelOptionsKey = "model_options";  // train::SaveCheckpoint
constexpr int64_t kTrainFormatVersion = 1;                      // train/checkpoint.cc writes it

// What the zip records say: a torch::serialize archive (TorchScript writes constants.pkl and
// code/ beside data.pkl) or a plain pickle (data.pkl only). CheckpointError for anything else.
bool IsSerializeArchive(const fs::path& path) {
  RequireFile(path);
  std::array<char, 4> magic{};
  {
    std::ifstream in(path, std::ios::binary);
    if (!in) throw IoError(path, "cannot open for reading");
    in.read(magic.data(), magic.size());
    if (in.gcount() < static_cast<std::streamsize>(magic.size())) {
      throw CheckpointError(path.string() + ": not a model file (" + std::to_string(in.gcount()) +
                            " bytes)");
    }
  }
  if (std::memcmp(magic.data(), "PK\x03\x04", magic.size()) != 0) {
    throw CheckpointError(path.string() +
                          ": not a model file (not a zip archive; a legacy torch.save file is "
                          "converted by tools/export_release_state_dict.py)");
  }
  bool has_data = false, has_constants = false;
  try {  // translates the zip reader's errors; the format is decided below, from the records
    caffe2::serialize::PyTorchStreamReader reader(path.string());
    has_data = reader.hasRecord("data.pkl");
    has_constants = reader.hasRecord("constants.pkl");
  } catch (const c10::Error& e) {
    throw CheckpointError(path.string() + ": unreadable zip archive, truncated or corrupt (" +
                          e.what_without_backtrace() + ")");
  }
  if (!has_data) {
    throw CheckpointError(path.string() + ": a zip archive without data.pkl, not a model file");
  }
  return has_constants;
}

// Loads a torch::serialize archive; CheckpointError when its contents do not load.
void LoadSerializeArchive(const fs::path& path, torch::serialize::InputArchive& archive) {
  try {
    archive.load_from(path.string());
  } catch (const c10::Error& e) {
    throw CheckpointError(path.string() + ": corrupt torch::serialize archive (" +
                          e.what_without_backtrace() + ")");
  }
}

// The format of `path`; for an archive, `archive` holds it loaded.
ModelFileFormat Inspect(const fs::path& path, torch::serialize::InputArchive& archive) {
  if (!IsSerializeArchive(path)) return ModelFileFormat::kStateDict;
  LoadSerializeArchive(path, archive);
  c10::IValue value;
  if (archive.try_read(kModelOptionsKey, value) && value.isString()) {
    return ModelFileFormat::kModelCheckpoint;
  }
  if (archive.try_read(kTrainFormatKey, value)) return ModelFileFormat::kTrainingCheckpoint;
  throw CheckpointError(path.string() + ": a torch::serialize archive with neither '" +
                        kModelOptionsKey + "' (model checkpoint) nor '" + kTrainFormatKey +
                        "' (training checkpoint)");
}

M3vsNet LoadTrainingCheckpoint(const fs::path& path,
                               torch::serialize::InputArchive& archive,
                               const M3vsNetOptions& fallback) {
  c10::IValue version, stored;
  archive.try_read(kTrainFormatKey, version);
  if (!version.isInt() || version.toInt() != kTrainFormatVersion) {
    throw CheckpointError(path.string() + ": unsupported training checkpoint format " +
                          (version.isInt() ? std::to_string(version.toInt()) : version.tagKind()));
  }
  if (!archive.try_read(kTrainModelOptionsKey, stored) || !stored.isString()) {
    throw CheckpointError(path.string() + ": training checkpoint without '" +
                          kTrainModelOptionsKey + "'");
  }
  M3vsNetOptions options = fallback;
  try {
    const M3vsNetOptions parsed = M3vsNetOptions::Parse(stored.toStringRef());
    options.feature_net = parsed.feature_net;
    options.normal_depth = parsed.normal_depth;
    options.alpha1 = parsed.alpha1;
  } catch (const InvalidArgument& e) {
    throw CheckpointError(path.string() + ": model options '" + stored.toStringRef() +
                          "': " + e.what());
  }
  torch::serialize::InputArchive weights;
  if (!archive.try_read("model", weights)) {
    throw CheckpointError(path.string() + ": training checkpoint without 'model'");
  }
  M3vsNet net(options);
  LoadModuleWeights(*net, weights, path);
  net->eval();
  return net;
}

void LoadModuleWeightsAt(torch::nn::Module& module,
                         torch::serialize::InputArchive& archive,
                         const std::string& prefix,
                         const fs::path& path) {
  auto load = [&](const std::string& name, at::Tensor& target, bool is_buffer) {
    at::Tensor value;
    if (!archive.try_read(name, value, is_buffer)) {
      throw CheckpointError(path.string() + ": missing " + prefix + name);
    }
    if (value.sizes() != target.sizes()) {
      std::ostringstream os;
      os << path.string() << ": " << prefix << name << " has shape " << value.sizes()
         << ", the model expects " << target.sizes();
      throw CheckpointError(os.str());
    }
    target.copy_(value);
  };
  for (auto& p : module.named_parameters(/*recurse=*/false)) load(p.key(), p.value(), false);
  for (auto& b : module.named_buffers(/*recurse=*/false)) load(b.key(), b.value(), true);
  for (auto& c : module.named_children()) {
    torch::serialize::InputArchive child;
    if (!archive.try_read(c.key(), child)) {
      throw CheckpointError(path.string() + ": missing module " + prefix + c.key());
    }
    LoadModuleWeightsAt(*c.value(), child, prefix + c.key() + ".", path);
  }
}

}  // namespace

const char* ToString(ModelFileFormat format) {
  switch (format) {
    case ModelFileFormat::kModelCheckpoint:
      return "model checkpoint";
    case ModelFileFormat::kTrainingCheckpoint:
      return "training checkpoint";
    case ModelFileFormat::kStateDict:
      return "state dict";
  }
  return "unknown";
}

ModelFileFormat DetectModelFileFormat(const fs::path& path) {
  torch::serialize::InputArchive archive;
  return Inspect(path, archive);
}

M3vsNet LoadAnyModel(const fs::path& path, const M3vsNetOptions& fallback) {
  torch::serialize::InputArchive archive;
  switch (Inspect(path, archive)) {
    case ModelFileFormat::kModelCheckpoint:
      return LoadCheckpoint(path);
    case ModelFileFormat::kTrainingCheckpoint:
      return LoadTrainingCheckpoint(path, archive, fallback);
    case ModelFileFormat::kStateDict:
      break;
  }
  M3vsNet net(fallback);
  const StateDict state_dict = ReadStateDict(path);
  try {
    LoadStateDict(*net, state_dict);
  } catch (const CheckpointError& e) {  // adds the path to the key-level message
    throw CheckpointError(path.string() + ": " + e.what());
  }
  net->eval();
  return net;
}

void LoadModuleWeights(torch::nn::Module& module,
                       torch::serialize::InputArchive& archive,
                       const fs::path& path) {
  torch::NoGradGuard no_grad;
  LoadModuleWeightsAt(module, archive, "", path);
}

}  // namespace m3vs::model
