#include "m3vs/train/checkpoint.h"

#include <ATen/CPUGeneratorImpl.h>
#include <ATen/core/ivalue.h>
#include <torch/serialize/input-archive.h>
#include <torch/serialize/output-archive.h>
#include <torch/utils.h>

#include <mutex>

#include "m3vs/model/model_file.h"
#include "m3vs/util/errors.h"
#include "m3vs/util/file_utils.h"

namespace m3vs::train {
namespace {

constexpr int64_t kFormatVersion = 1;

void WriteState(torch::serialize::OutputArchive& ar, const TrainState& s) {
  ar.write("m3vs_format", c10::IValue(kFormatVersion));
  ar.write("epoch", c10::IValue(s.epoch));
  ar.write("step_in_epoch", c10::IValue(s.step_in_epoch));
  ar.write("global_step", c10::IValue(s.global_step));
  ar.write("nonfinite_skipped", c10::IValue(s.nonfinite_skipped));
  ar.write("config", c10::IValue(s.config));
  ar.write("model_options", c10::IValue(s.model_options));
  ar.write("vgg_source", c10::IValue(s.vgg_source));
  ar.write("data", c10::IValue(s.data));
  if (s.rng_state.defined()) ar.write("rng_state", s.rng_state, /*is_buffer=*/true);
}

TrainState ReadState(torch::serialize::InputArchive& ar, const std::filesystem::path& path) {
  c10::IValue v;
  if (!ar.try_read("m3vs_format", v)) {
    throw CheckpointError(path.string() + ": not an m3vs training checkpoint (no m3vs_format)");
  }
  if (v.toInt() != kFormatVersion) {
    throw CheckpointError(path.string() + ": unsupported checkpoint format " +
                          std::to_string(v.toInt()));
  }
  TrainState s;
  auto read_int = [&](const char* key) {
    c10::IValue x;
    ar.read(key, x);
    return x.toInt();
  };
  auto read_str = [&](const char* key) {
    c10::IValue x;
    return ar.try_read(key, x) ? x.toStringRef() : std::string();
  };
  s.epoch = read_int("epoch");
  s.step_in_epoch = read_int("step_in_epoch");
  s.global_step = read_int("global_step");
  s.nonfinite_skipped = read_int("nonfinite_skipped");
  s.config = read_str("config");
  s.model_options = read_str("model_options");
  s.vgg_source = read_str("vgg_source");
  s.data = read_str("data");  // absent in checkpoints written before it was recorded
  at::Tensor rng;
  if (ar.try_read("rng_state", rng, /*is_buffer=*/true)) {
    // The generator copies the state's bytes as they are: a byte tensor inside its storage.
    if (rng.scalar_type() != at::kByte || rng.dim() != 1 || !rng.is_contiguous()) {
      throw CheckpointError(path.string() + ": rng_state is not a contiguous 1-D uint8 tensor");
    }
    model::CheckTensorStorage(path, "rng_state", rng);
    s.rng_state = rng;
  }
  return s;
}

// Checks the file as model::DetectModelFileFormat does (zip container, pickles, TorchScript
// sources; model/zip_check.h), then runs `f`, turning LibTorch's exceptions
// into CheckpointErrors naming `path`.
template <typename F>
auto Guard(const std::filesystem::path& path, F&& f) {
  RequireFile(path);
  model::CheckModelFileContainer(path);
  try {
    return f();
  } catch (const Error&) {
    throw;
  } catch (const c10::Error& e) {  // without LibTorch's backtrace
    throw CheckpointError(path.string() +
                          ": corrupt or incompatible checkpoint: " + e.what_without_backtrace());
  } catch (const std::exception& e) {
    throw CheckpointError(path.string() + ": corrupt or incompatible checkpoint: " + e.what());
  }
}

}  // namespace

at::Tensor CaptureRngState() {
  auto gen = at::detail::getDefaultCPUGenerator();
  std::lock_guard<std::mutex> lock(gen.mutex());
  return gen.get_state();
}

void RestoreRngState(const at::Tensor& state) {
  if (!state.defined()) return;
  auto gen = at::detail::getDefaultCPUGenerator();
  std::lock_guard<std::mutex> lock(gen.mutex());
  gen.set_state(state);
}

void SaveCheckpoint(const std::filesystem::path& path,
                    const torch::nn::Module& model,
                    const torch::optim::Optimizer& optimizer,
                    const TrainState& state) {
  torch::serialize::OutputArchive root, model_ar, optim_ar;
  model.save(model_ar);
  optimizer.save(optim_ar);
  root.write("model", model_ar);
  root.write("optimizer", optim_ar);
  WriteState(root, state);
  // Not save_to(filename): a full disk under it terminates the process (WriteBytesAtomically).
  WriteBytesAtomically(path, [&](const ByteSink& sink) { root.save_to(sink); });
}

TrainState ReadTrainState(const std::filesystem::path& path) {
  return Guard(path, [&] {
    torch::serialize::InputArchive ar;
    ar.load_from(path.string());
    return ReadState(ar, path);
  });
}

TrainState LoadCheckpoint(const std::filesystem::path& path,
                          torch::nn::Module& model,
                          torch::optim::Optimizer& optimizer,
                          const std::string& expected_model_options) {
  return Guard(path, [&] {
    torch::serialize::InputArchive ar, model_ar, optim_ar;
    ar.load_from(path.string());
    TrainState s = ReadState(ar, path);
    if (!expected_model_options.empty() && s.model_options != expected_model_options) {
      throw CheckpointError(path.string() + ": checkpoint model options {" + s.model_options +
                            "} differ from the configured {" + expected_model_options + "}");
    }
    ar.read("model", model_ar);
    ar.read("optimizer", optim_ar);
    model::LoadModuleWeights(model, model_ar, path);
    optimizer.load(optim_ar);
    return s;
  });
}

std::filesystem::path LatestCheckpoint(const std::filesystem::path& dir) {
  std::filesystem::path best;
  int64_t best_step = -1;
  if (!std::filesystem::is_directory(dir)) return best;
  for (const auto& e : std::filesystem::directory_iterator(dir)) {
    if (e.path().extension() != ".ckpt" || e.path().filename().string()[0] == '.') continue;
    try {
      const int64_t step = ReadTrainState(e.path()).global_step;
      if (step > best_step) best_step = step, best = e.path();
    } catch (const Error&) {
      // Unreadable files are not candidates.
    }
  }
  return best;
}

}  // namespace m3vs::train
