#include "m3vs/model/checkpoint.h"

#include <ATen/ATen.h>
#include <torch/csrc/autograd/grad_mode.h>
#include <torch/serialize.h>
#include <torch/serialize/archive.h>

#include <algorithm>
#include <map>
#include <sstream>

#include "m3vs/model/model_file.h"
#include "m3vs/util/errors.h"
#include "m3vs/util/file_utils.h"

namespace m3vs::model {
namespace {

constexpr const char* kOptionsKey = "m3vs_options";
constexpr const char* kProvenanceKey = "m3vs_provenance";
constexpr const char* kModulePrefix = "module.";

// A native archive; CheckpointError when `path` is not one.
void LoadArchive(const std::filesystem::path& path, torch::serialize::InputArchive& archive) {
  RequireFile(path);
  CheckModelFileContainer(path);  // before LibTorch's reader, which trusts what a file claims
  try {
    archive.load_from(path.string());
  } catch (const c10::Error& e) {
    throw CheckpointError(path.string() + ": not an m3vs checkpoint (" +
                          e.what_without_backtrace() + ")");
  } catch (const std::exception& e) {  // torch::jit::ErrorReport from the TorchScript importer
    throw CheckpointError(path.string() + ": not an m3vs checkpoint (" + e.what() + ")");
  }
}

std::string ShapeString(at::IntArrayRef s) {
  std::ostringstream os;
  os << s;
  return os.str();
}

std::string JoinFirst(const std::vector<std::string>& names, size_t limit = 8) {
  std::string out;
  for (size_t i = 0; i < names.size() && i < limit; ++i) out += (i ? ", " : "") + names[i];
  if (names.size() > limit) out += ", ... (" + std::to_string(names.size()) + " in all)";
  return out;
}

}  // namespace

StateDict GetStateDict(const torch::nn::Module& module) {
  StateDict out;
  for (const auto& item : module.named_parameters(/*recurse=*/true)) {
    out.emplace_back(item.key(), item.value());
  }
  for (const auto& item : module.named_buffers(/*recurse=*/true)) {
    out.emplace_back(item.key(), item.value());
  }
  return out;
}

StateDict ReadStateDict(const std::filesystem::path& path) {
  CheckModelFileContainer(path);  // before the unpickler, which trusts what a file claims
  const std::string bytes = ReadFileToString(path);
  c10::IValue value;
  try {
    value = torch::pickle_load(std::vector<char>(bytes.begin(), bytes.end()));
  } catch (const c10::Error& e) {
    throw CheckpointError(path.string() + ": not a readable pickled state dict (" +
                          e.what_without_backtrace() + ")");
  }
  if (!value.isGenericDict()) {
    throw CheckpointError(path.string() + ": expected a dict of tensors, got " + value.tagKind() +
                          " (export a .ckpt with tools/export_release_state_dict.py)");
  }
  StateDict out;
  for (const auto& entry : value.toGenericDict()) {
    if (!entry.key().isString()) throw CheckpointError(path.string() + ": non-string key");
    const std::string name = entry.key().toStringRef();
    if (!entry.value().isTensor()) {
      throw CheckpointError(path.string() + ": value of '" + name + "' is not a tensor (" +
                            entry.value().tagKind() + ")");
    }
    out.emplace_back(name, entry.value().toTensor());
    CheckTensorStorage(path, name, out.back().second);
  }
  std::sort(out.begin(), out.end(), [](const auto& a, const auto& b) { return a.first < b.first; });
  return out;
}

void WriteStateDict(const std::filesystem::path& path, const StateDict& state_dict) {
  c10::Dict<std::string, at::Tensor> dict;
  for (const auto& [name, tensor] : state_dict) dict.insert(name, tensor.detach().cpu());
  const std::vector<char> bytes = torch::pickle_save(c10::IValue(dict));
  WriteStreamAtomically(path, [&](std::ostream& out) { out.write(bytes.data(), bytes.size()); });
}

void LoadStateDict(torch::nn::Module& module, const StateDict& state_dict) {
  const bool all_prefixed =
      !state_dict.empty() && std::all_of(state_dict.begin(), state_dict.end(), [](const auto& kv) {
        return kv.first.rfind(kModulePrefix, 0) == 0;
      });
  std::map<std::string, at::Tensor> given;
  for (const auto& [name, tensor] : state_dict) {
    given[all_prefixed ? name.substr(std::string(kModulePrefix).size()) : name] = tensor;
  }
  auto own = GetStateDict(module);
  std::vector<std::string> missing, mismatched, unexpected;
  std::map<std::string, bool> known;
  for (const auto& [name, tensor] : own) {
    known[name] = true;
    auto it = given.find(name);
    if (it == given.end()) {
      missing.push_back(name);
    } else if (it->second.sizes() != tensor.sizes()) {
      mismatched.push_back(name + " (file " + ShapeString(it->second.sizes()) + ", model " +
                           ShapeString(tensor.sizes()) + ")");
    }
  }
  for (const auto& kv : given) {
    if (!known.count(kv.first)) unexpected.push_back(kv.first);
  }
  if (!missing.empty() || !mismatched.empty() || !unexpected.empty()) {
    std::string msg = "state dict does not match the model:";
    if (!missing.empty()) msg += " missing keys: " + JoinFirst(missing) + ";";
    if (!unexpected.empty()) msg += " unexpected keys: " + JoinFirst(unexpected) + ";";
    if (!mismatched.empty()) msg += " shape mismatches: " + JoinFirst(mismatched) + ";";
    msg +=
        " (a feature_net mismatch shows up as conv12..conv14 (release), lateral/fuse (paper) or "
        "'feature' (plain) keys)";
    throw CheckpointError(msg);
  }
  torch::NoGradGuard no_grad;
  for (auto& [name, tensor] : own) tensor.copy_(given[name].to(tensor.device(), tensor.dtype()));
}

void SaveCheckpoint(const std::filesystem::path& path,
                    M3vsNet& model,
                    const std::string& provenance) {
  torch::serialize::OutputArchive archive;
  archive.write(kOptionsKey, c10::IValue(model->options().ToString()));
  if (!provenance.empty()) archive.write(kProvenanceKey, c10::IValue(provenance));
  model->save(archive);
  WriteBytesAtomically(path, [&](const ByteSink& sink) { archive.save_to(sink); });  // ENOSPC-safe
}

M3vsNet LoadCheckpoint(const std::filesystem::path& path) {
  torch::serialize::InputArchive archive;
  LoadArchive(path, archive);
  c10::IValue options_value;
  if (!archive.try_read(kOptionsKey, options_value) || !options_value.isString()) {
    throw CheckpointError(path.string() + ": no '" + std::string(kOptionsKey) +
                          "' entry (not written by m3vs::model::SaveCheckpoint)");
  }
  M3vsNetOptions options;
  try {
    options = M3vsNetOptions::Parse(options_value.toStringRef());
  } catch (const InvalidArgument& e) {
    throw CheckpointError(path.string() + ": bad stored options: " + e.what());
  }
  M3vsNet model(options);
  try {
    model->load(archive);
  } catch (const c10::Error& e) {
    throw CheckpointError(path.string() + ": weights do not match the stored options (" +
                          e.what_without_backtrace() + ")");
  }
  // Module::load adopts the file's tensors: check each against its storage.
  for (const auto& [name, tensor] : GetStateDict(*model)) CheckTensorStorage(path, name, tensor);
  model->eval();  // a fresh module is in training mode; loaded weights are for inference
  return model;
}

std::string ReadCheckpointProvenance(const std::filesystem::path& path) {
  torch::serialize::InputArchive archive;
  LoadArchive(path, archive);
  c10::IValue v;
  if (archive.try_read(kProvenanceKey, v) && v.isString()) return v.toStringRef();
  return "";
}

}  // namespace m3vs::model
