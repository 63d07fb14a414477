#include "m3vs/model/model_file.h"

#include <ATen/core/ivalue.h>
#include <caffe2/serialize/inline_container.h>
#include <torch/csrc/autograd/grad_mode.h>

#include <array>
#include <cstring>
#include <fstream>
#include <sstream>

#include "m3vs/model/checkpoint.h"
#include "m3vs/model/zip_check.h"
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
  CheckTorchZipFile(path);  // LibTorch's reader trusts the sizes a file claims
  bool has_data = false, has_constants = false;
  std::vector<std::pair<std::string, std::string>> sources;  // code/**.py: TorchScript
  try {  // translates the zip reader's errors; the format is decided below, from the records
    caffe2::serialize::PyTorchStreamReader reader(path.string());
    has_data = reader.hasRecord("data.pkl");
    has_constants = reader.hasRecord("constants.pkl");
    for (const std::string& name : reader.getAllRecords()) {
      if (name.rfind("code/", 0) != 0 || name.size() < 3 ||
          name.compare(name.size() - 3, 3, ".py") != 0) {
        continue;
      }
      const auto [data, size] = reader.getRecord(name);
      sources.emplace_back(name, std::string(static_cast<const char*>(data.get()), size));
    }
  } catch (const c10::Error& e) {
    throw CheckpointError(path.string() + ": unreadable zip archive, truncated or corrupt (" +
                          e.what_without_backtrace() + ")");
  } catch (const std::exception& e) {
    throw CheckpointError(path.string() + ": unreadable zip archive, truncated or corrupt (" +
                          e.what() + ")");
  }
  if (!has_data) {
    throw CheckpointError(path.string() + ": a zip archive without data.pkl, not a model file");
  }
  // LibTorch's TorchScript importer compiles these, and crashes on hostile ones.
  CheckTorchScriptSources(path, sources);
  return has_constants;
}

// Loads a torch::serialize archive; CheckpointError when its contents do not load.
// The TorchScript importer throws torch::jit::ErrorReport (a std::exception, not a c10::Error)
// for code/ records that do not compile, e.g. a type whose record is missing.
void LoadSerializeArchive(const fs::path& path, torch::serialize::InputArchive& archive) {
  try {
    archive.load_from(path.string());
  } catch (const c10::Error& e) {
    throw CheckpointError(path.string() + ": corrupt torch::serialize archive (" +
                          e.what_without_backtrace() + ")");
  } catch (const std::exception& e) {
    throw CheckpointError(path.string() + ": corrupt torch::serialize archive (" + e.what() + ")");
  }
}

// Runs `f`; an exception of LibTorch's that escapes it (a record of an unexpected type, a
// tensor that does not load, an allocation that fails) becomes a CheckpointError naming `path`.
template <typename F>
auto Guarded(const fs::path& path, F&& f) {
  try {
    return f();
  } catch (const Error&) {
    throw;
  } catch (const c10::Error& e) {
    throw CheckpointError(path.string() + ": corrupt model file (" + e.what_without_backtrace() +
                          ")");
  } catch (const std::exception& e) {
    throw CheckpointError(path.string() + ": corrupt model file (" + e.what() + ")");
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
    CheckTensorStorage(path, prefix + name, value);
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

void CheckModelFileContainer(const fs::path& path) {
  Guarded(path, [&] { (void)IsSerializeArchive(path); });
}

ModelFileFormat DetectModelFileFormat(const fs::path& path) {
  return Guarded(path, [&] {
    torch::serialize::InputArchive archive;
    return Inspect(path, archive);
  });
}

M3vsNet LoadAnyModel(const fs::path& path, const M3vsNetOptions& fallback) {
  return Guarded(path, [&] {
    torch::serialize::InputArchive archive;
    switch (Inspect(path, archive)) {
      case ModelFileFormat::kModelCheckpoint:
        return LoadCheckpoint(path);  // checks the file's tensors against their storage
      case ModelFileFormat::kTrainingCheckpoint:
        return LoadTrainingCheckpoint(path, archive, fallback);
      case ModelFileFormat::kStateDict:
        break;
    }
    M3vsNet net(fallback);
    const StateDict state_dict = ReadStateDict(path);  // checks each tensor's storage
    try {
      LoadStateDict(*net, state_dict);
    } catch (const CheckpointError& e) {  // adds the path to the key-level message
      throw CheckpointError(path.string() + ": " + e.what());
    }
    net->eval();
    return net;
  });
}

void CheckTensorStorage(const fs::path& path, const std::string& name, const at::Tensor& tensor) {
  if (!tensor.defined() || tensor.numel() == 0) return;
  if (tensor.layout() != at::kStrided || !tensor.device().is_cpu() || !tensor.has_storage()) {
    throw CheckpointError(path.string() + ": tensor " + name + " is not a dense CPU tensor");
  }
  // The last element's index, in unsigned 128 bits: a file's strides can be anything.
  unsigned __int128 last = 0;
  bool negative = tensor.storage_offset() < 0;
  for (int64_t d = 0; d < tensor.dim(); ++d) {
    negative = negative || tensor.stride(d) < 0;
    if (!negative) last += static_cast<unsigned __int128>(tensor.size(d) - 1) * tensor.stride(d);
  }
  const unsigned __int128 needed =
      (last + static_cast<uint64_t>(std::max<int64_t>(0, tensor.storage_offset())) + 1) *
      tensor.element_size();
  if (negative || needed > tensor.storage().nbytes()) {
    std::ostringstream os;
    os << path.string() << ": tensor " << name << " of shape " << tensor.sizes() << ", strides "
       << tensor.strides() << " and offset " << tensor.storage_offset() << " lies outside its "
       << tensor.storage().nbytes() << "-byte storage";
    throw CheckpointError(os.str());
  }
}

void LoadModuleWeights(torch::nn::Module& module,
                       torch::serialize::InputArchive& archive,
                       const fs::path& path) {
  torch::NoGradGuard no_grad;
  Guarded(path, [&] { LoadModuleWeightsAt(module, archive, "", path); });
}

}  // namespace m3vs::model
