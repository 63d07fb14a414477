#include "m3vs/train/trainer.h"

#include <ATen/ATen.h>
#include <torch/optim/adam.h>
#include <torch/utils.h>

#include <algorithm>
#include <atomic>
#include <cmath>
#include <csignal>
#include <cstdio>
#include <cstdlib>
#include <fstream>
#include <functional>
#include <sstream>

#include "m3vs/model/checkpoint.h"
#include "m3vs/model/model_file.h"
#include "m3vs/train/lr_schedule.h"
#include "m3vs/util/errors.h"
#include "m3vs/util/file_utils.h"
#include "m3vs/util/logging.h"
#include "m3vs/util/metrics.h"
#include "m3vs/util/progress.h"
#include "m3vs/util/system.h"

namespace m3vs::train {
namespace {

std::atomic<bool> g_stop_requested{false};

// Runs with this many epochs or more are bounded by steps or time only (no "/E" in the bar).
constexpr int64_t kOpenEndedEpochs = 1000000;

extern "C" void HandleStopSignal(int) { g_stop_requested.store(true); }

// The options that change the parameters or what they mean; runtime knobs (tiling, precision)
// may differ between training and a resumed run.
std::string ModelIdentity(const model::M3vsNetOptions& o) {
  std::ostringstream os;
  os << "feature_net=" << model::ToString(o.feature_net) << " normal_depth=" << o.normal_depth
     << " alpha1=" << o.alpha1;
  return os.str();
}

loss::LossOptions EffectiveLossOptions(const TrainConfig& c) {
  loss::LossOptions o = c.loss;
  if (c.train.mode == TrainMode::kSupervised) {
    o.photo.enabled = o.ssim.enabled = o.smooth.enabled = o.feature.enabled = false;
    o.supervised.enabled = true;
  }
  return o;
}

std::string JsonNumber(double v) {
  if (!std::isfinite(v)) return "null";
  char buf[32];
  std::snprintf(buf, sizeof(buf), "%.9g", v);
  return buf;
}

void AppendLine(const std::filesystem::path& path, const std::string& line) {
  AppendToFile(path, line + '\n');  // IoError with errno's text (a full disk) on failure
}

// The integer after `"key":` in a JSON row, or -1.
int64_t JsonInt(const std::string& row, const std::string& key) {
  const size_t at = row.find("\"" + key + "\":");
  return at == std::string::npos ? -1 : std::atoll(row.c_str() + at + key.size() + 3);
}

// Keeps the complete lines of `path` that `keep` accepts (a torn last line never); rewrites the
// file atomically when any is dropped. Returns how many were dropped.
int TrimLines(const std::filesystem::path& path,
              const std::function<bool(const std::string&)>& keep) {
  if (!std::filesystem::exists(path)) return 0;
  const std::string text = ReadFileToString(path);
  std::string kept;
  int dropped = 0;
  for (size_t begin = 0; begin < text.size();) {
    const size_t end = text.find('\n', begin);
    const std::string line = text.substr(begin, end == std::string::npos ? end : end - begin);
    if (end != std::string::npos && keep(line)) {
      kept += line + '\n';
    } else {
      ++dropped;
    }
    if (end == std::string::npos) break;
    begin = end + 1;
  }
  if (dropped > 0) WriteStreamAtomically(path, [&](std::ostream& out) { out << kept; });
  return dropped;
}

}  // namespace

void Trainer::RequestStop() { g_stop_requested.store(true); }
void Trainer::ClearStopRequest() { g_stop_requested.store(false); }
void Trainer::InstallSignalHandlers() {
  std::signal(SIGINT, HandleStopSignal);
  std::signal(SIGTERM, HandleStopSignal);
}

Trainer::Trainer(TrainConfig config, Distributed* distributed)
    : config_(std::move(config)), distributed_(distributed), device_(config_.train.device) {
  config_.Check();
  config_.model.precision = model::ResolvePrecision(config_.model.precision, device_.type());
  CheckArg(config_.model.precision != model::Precision::kFloat16,
           "model.precision fp16 is for inference: fp16 training would need loss scaling, which "
           "m3vs does not implement; train in bf16 (float32 master weights) or fp32");
  SetNumThreads(static_cast<int>(config_.train.threads));
  torch::manual_seed(config_.train.seed);
  model_ = model::M3vsNet(config_.model);
  if (!config_.train.init_weights.empty()) {
    // Fine-tuning (m3vs adapt, real scans after synthetic ones): the weights, not the optimiser.
    model::M3vsNet init = model::LoadAnyModel(config_.train.init_weights, config_.model);
    model::LoadStateDict(*model_, model::GetStateDict(*init));
    LogInfo("initial weights from " + config_.train.init_weights);
  }
  model_->to(device_);
  const loss::LossOptions loss_options = EffectiveLossOptions(config_);
  loss_ = std::make_unique<loss::MultiMetricLoss>(loss_options);
  if (!loss_options.RequiredVggLayers().empty()) {
    std::optional<std::filesystem::path> weights;
    if (!config_.train.vgg_weights.empty()) weights = config_.train.vgg_weights;
    vgg_ = loss::MakeVgg16(weights, config_.train.seed);
    loss::FreezeVgg16(vgg_, device_, model::UNetDtype(config_.model.precision));
    state_.vgg_source = vgg_->source();
  }
  optimizer_ = std::make_unique<torch::optim::Adam>(
      model_->parameters(),
      torch::optim::AdamOptions(config_.train.lr.base_lr)
          .betas({config_.train.adam_beta1, config_.train.adam_beta2})
          .eps(config_.train.adam_eps)
          .weight_decay(config_.train.weight_decay));
  state_.config = config_.ToString();
  state_.model_options = ModelIdentity(config_.model);
  if (distributed_) {
    // Every rank starts from rank 0's weights (and BatchNorm statistics).
    std::vector<at::Tensor> tensors = model_->parameters();
    for (auto& b : model_->buffers()) tensors.push_back(b);
    torch::NoGradGuard no_grad;
    distributed_->Broadcast(tensors);
  }
}

void Trainer::Resume(const std::filesystem::path& checkpoint_or_dir) {
  LockOutput();
  std::filesystem::path path = checkpoint_or_dir;
  if (std::filesystem::is_directory(path)) {
    path = LatestCheckpoint(path);
    if (path.empty()) throw CheckpointError(checkpoint_or_dir.string() + ": no checkpoint found");
  }
  state_ = LoadCheckpoint(path, *model_, *optimizer_, ModelIdentity(config_.model));
  RestoreRngState(state_.rng_state);
  state_.config = config_.ToString();
  if (vgg_) state_.vgg_source = vgg_->source();
  LogInfo("resumed from " + path.string() + " at epoch " + std::to_string(state_.epoch) +
          ", step " + std::to_string(state_.global_step));
}

std::filesystem::path Trainer::ResumeLatest() {
  const auto dir = std::filesystem::path(config_.train.out_dir) / "checkpoints";
  const auto latest = LatestCheckpoint(dir);
  if (latest.empty()) {
    LogInfo("no checkpoint in " + dir.string() + ": starting fresh");
    return {};
  }
  Resume(latest);
  return latest;
}

void Trainer::WriteCheckpoint(const std::string& name) {
  if (!IsMain()) return;
  state_.rng_state = CaptureRngState();
  last_checkpoint_ =
      std::filesystem::path(config_.train.out_dir) / "checkpoints" / (name + ".ckpt");
  SaveCheckpoint(last_checkpoint_, *model_, *optimizer_, state_);
  // The latest weights as a native model checkpoint, for `m3vs infer --checkpoint`.
  model::SaveCheckpoint(
      std::filesystem::path(config_.train.out_dir) / "model.ckpt", model_, Provenance());
}

void Trainer::LockOutput() {
  if (!IsMain() || lock_) return;
  const std::filesystem::path out = config_.train.out_dir;
  lock_ = std::make_unique<DirectoryLock>(out, "m3vs train");
  // Under the lock no other writer is live: any temporary file is a killed run's.
  const int stale = RemoveStaleTemporaries(out) + RemoveStaleTemporaries(out / "checkpoints");
  if (stale > 0) LogInfo("removed " + std::to_string(stale) + " temporary files of a killed run");
}

void Trainer::TrimLogs() {
  if (!IsMain()) return;
  const std::filesystem::path out = config_.train.out_dir;
  // Rows at or past the start position (epoch, batch) are a killed run's, redone from here.
  const auto before_start = [&](int64_t epoch, int64_t batch) {
    return epoch >= 0 && batch >= 0 &&
           (epoch < state_.epoch || (epoch == state_.epoch && batch < state_.step_in_epoch));
  };
  int dropped = TrimLines(out / "metrics.jsonl", [&](const std::string& row) {
    return before_start(JsonInt(row, "epoch"), JsonInt(row, "batch"));
  });
  TrimLines(out / "metrics.csv", [&](const std::string& row) {
    if (row.rfind("step,", 0) == 0) return true;  // the header
    const size_t a = row.find(','), b = row.find(',', a + 1);
    if (a == std::string::npos || b == std::string::npos) return false;
    return before_start(std::atoll(row.c_str() + a + 1), std::atoll(row.c_str() + b + 1));
  });
  // A validation row is written before its epoch's checkpoint: kept iff that epoch is done.
  dropped += TrimLines(out / "validation.jsonl", [&](const std::string& row) {
    const int64_t epoch = JsonInt(row, "epoch");
    return epoch >= 0 && epoch < state_.epoch;
  });
  if (dropped > 0)
    LogInfo("dropped " + std::to_string(dropped) + " log rows past epoch " +
            std::to_string(state_.epoch) + " batch " + std::to_string(state_.step_in_epoch));
}

void Trainer::SetDataDescription(std::string data) { state_.data = std::move(data); }

std::string Trainer::Provenance() const {
  std::ostringstream os;
  os << "trained by m3vs train: " << state_.global_step << " steps";
  if (!config_.train.init_weights.empty()) os << " from " << config_.train.init_weights;
  os << "\nvgg16: " << (state_.vgg_source.empty() ? "(not used)" : state_.vgg_source)
     << "\nconfig:\n"
     << state_.config << "data:\n"
     << state_.data;
  return os.str();
}

void Trainer::LogStep(const StepRecord& r) {
  if (!IsMain() || (r.step % config_.train.log_every != 0 && !r.skipped)) return;
  const std::filesystem::path dir = config_.train.out_dir;
  std::ostringstream json;
  json << "{\"step\":" << r.step << ",\"epoch\":" << r.epoch << ",\"batch\":" << r.batch
       << ",\"lr\":" << JsonNumber(r.lr) << ",\"seconds\":" << JsonNumber(r.seconds)
       << ",\"skipped\":" << (r.skipped ? "true" : "false");
  for (const auto& [k, v] : r.scalars) json << ",\"" << k << "\":" << JsonNumber(v);
  json << "}";
  AppendLine(dir / "metrics.jsonl", json.str());
  const std::filesystem::path csv = dir / "metrics.csv";
  if (csv_columns_.empty()) {
    for (const auto& kv : r.scalars) csv_columns_.push_back(kv.first);
    if (!std::filesystem::exists(csv)) {
      std::string header = "step,epoch,batch,lr,seconds,skipped";
      for (const auto& c : csv_columns_) header += "," + c;
      AppendLine(csv, header);
    }
  }
  std::ostringstream row;
  row << r.step << "," << r.epoch << "," << r.batch << "," << JsonNumber(r.lr) << ","
      << JsonNumber(r.seconds) << "," << (r.skipped ? 1 : 0);
  for (const auto& c : csv_columns_) {
    double v = NAN;
    for (const auto& kv : r.scalars) {
      if (kv.first == c) v = kv.second;
    }
    row << "," << (std::isfinite(v) ? JsonNumber(v) : "");
  }
  AppendLine(csv, row.str());
}

StepRecord Trainer::Step(const geometry::ViewBatch& batch, int64_t epoch, int64_t index) {
  Timer timer;
  StepRecord rec;
  rec.epoch = epoch;
  rec.batch = index;
  rec.lr = LearningRateAt(config_.train.lr, static_cast<int>(epoch));
  batch.Check();
  TrainStepModules modules;
  modules.model = model_;
  modules.vgg = vgg_;
  modules.vgg_layers = loss_->options().RequiredVggLayers();
  modules.loss = [this](const loss::LossInputs& in) { return loss_->Compute(in); };
  modules.optimizer = optimizer_.get();
  modules.train = &config_.train;
  modules.distributed = distributed_;
  const TrainStepResult result = RunTrainStep(modules, batch.To(device_));
  if (!result.finite) {
    rec.skipped = true;
    ++state_.nonfinite_skipped;
    if (++consecutive_nonfinite_ >= config_.train.max_consecutive_nonfinite) {
      throw Error("training stopped: " + std::to_string(consecutive_nonfinite_) +
                  " consecutive steps had a NaN/Inf loss or gradient (epoch " +
                  std::to_string(epoch) + ", batch " + std::to_string(index) +
                  "); lower train.lr or check the data");
    }
    LogWarning("non-finite loss or gradient at epoch " + std::to_string(epoch) + " batch " +
               std::to_string(index) + ": step skipped");
  } else {
    consecutive_nonfinite_ = 0;
    ++state_.global_step;
  }
  rec.step = state_.global_step;
  rec.scalars = result.loss.Scalars();
  rec.seconds = timer.Seconds();
  return rec;
}

TrainSummary Trainer::Run(BatchSource& train, BatchSource* val) {
  TrainSummary summary;
  LockOutput();  // creates train.out_dir
  TrimLogs();
  const Timer run_timer;
  const double max_seconds = config_.train.max_minutes * 60.0;
  for (int64_t epoch = state_.epoch; epoch < config_.train.epochs; ++epoch) {
    const double lr = LearningRateAt(config_.train.lr, static_cast<int>(epoch));
    for (auto& group : optimizer_->param_groups()) {
      static_cast<torch::optim::AdamOptions&>(group.options()).lr(lr);
    }
    const int64_t first = state_.step_in_epoch;
    train.StartEpoch(epoch, first);
    // The bar counts what this epoch will run: up to train.max_steps when that comes first.
    int64_t total = train.BatchesPerEpoch() - first;
    if (config_.train.max_steps > 0) {
      total = std::min(total, std::max<int64_t>(0, config_.train.max_steps - state_.global_step));
    }
    const bool open_ended = config_.train.epochs >= kOpenEndedEpochs;  // m3vs adapt
    ProgressBar bar("epoch " + std::to_string(epoch + 1) +
                        (open_ended ? "" : "/" + std::to_string(config_.train.epochs)),
                    total,
                    "it",
                    IsMain());
    int64_t index = first;
    while (auto batch = train.Next()) {
      StepRecord rec = Step(*batch, epoch, index++);
      state_.epoch = epoch;
      state_.step_in_epoch = index;
      ++summary.steps_taken;
      LogStep(rec);
      if (on_step) on_step(rec);
      char status[96];
      std::snprintf(status,
                    sizeof(status),
                    "loss %.4f lr %.2e",
                    rec.scalars.empty() ? NAN : rec.scalars.front().second,
                    rec.lr);
      bar.Tick(1, status);
      summary.steps.push_back(std::move(rec));
      const int64_t step = state_.global_step;
      const bool at_max = (config_.train.max_steps > 0 && step >= config_.train.max_steps) ||
                          (max_seconds > 0 && run_timer.Seconds() >= max_seconds);
      if (g_stop_requested.load() || at_max) {
        char name[32];
        std::snprintf(name, sizeof(name), "step_%08lld", static_cast<long long>(step));
        WriteCheckpoint(name);
        summary.interrupted = g_stop_requested.load();
        if (summary.interrupted)
          LogWarning("stop requested: checkpoint " + last_checkpoint_.string());
        summary.global_step = step;
        summary.nonfinite_skipped = state_.nonfinite_skipped;
        summary.last_checkpoint = last_checkpoint_;
        return summary;
      }
      if (config_.train.checkpoint_every > 0 && !summary.steps.back().skipped &&
          step % config_.train.checkpoint_every == 0) {
        char name[32];
        std::snprintf(name, sizeof(name), "step_%08lld", static_cast<long long>(step));
        WriteCheckpoint(name);
      }
    }
    bar.Finish();
    // Validation before the epoch's checkpoint: a run killed while validating redoes it.
    if (val) {
      ValidationRecord v = Validate(*val, epoch);
      if (IsMain()) {
        std::ostringstream json;
        json << "{\"epoch\":" << v.epoch << ",\"samples\":" << v.samples
             << ",\"mae\":" << JsonNumber(v.mae) << ",\"within_2\":" << JsonNumber(v.within_2)
             << ",\"within_4\":" << JsonNumber(v.within_4)
             << ",\"within_8\":" << JsonNumber(v.within_8) << "}";
        AppendLine(std::filesystem::path(config_.train.out_dir) / "validation.jsonl", json.str());
        LogInfo("validation epoch " + std::to_string(epoch) + ": " + json.str());
      }
      summary.validations.push_back(v);
    }
    state_.epoch = epoch + 1;
    state_.step_in_epoch = 0;
    char name[32];
    std::snprintf(name, sizeof(name), "epoch_%04lld", static_cast<long long>(epoch));
    WriteCheckpoint(name);
  }
  summary.global_step = state_.global_step;
  summary.nonfinite_skipped = state_.nonfinite_skipped;
  summary.last_checkpoint = last_checkpoint_;
  return summary;
}

void AccumulateValidation(const at::Tensor& depth,
                          const at::Tensor& gt,
                          const at::Tensor& mask,
                          ValidationRecord* v) {
  const at::Tensor err =
      (depth.cpu() - gt.cpu()).abs().masked_select(mask.cpu()).to(at::kFloat).contiguous();
  const int64_t n = err.numel();
  if (n == 0) return;
  const float* e = err.data_ptr<float>();
  // The same boundary as eval-depth: one shared definition of "within t".
  const auto percent = [&](double t) { return 100.0 * CountWithin(e, n, t) / n; };
  v->mae += err.to(at::kDouble).mean().item<double>();
  v->within_2 += percent(2);
  v->within_4 += percent(4);
  v->within_8 += percent(8);
  ++v->samples;
}

ValidationRecord Trainer::Validate(BatchSource& val, int64_t epoch) {
  ValidationRecord v;
  v.epoch = epoch;
  torch::NoGradGuard no_grad;
  model_->eval();
  val.StartEpoch(0, 0);
  while (auto b = val.Next()) {
    if (!b->depth_gt.defined()) throw DataError("validation batches need GT depth");
    b->Check();
    const auto out = model_->forward(b->To(device_));
    const at::Tensor depth = (out.refined_depth.defined() ? out.refined_depth : out.depth).cpu();
    const at::Tensor gt = b->depth_gt.cpu();
    const at::Tensor mask = (b->mask.cpu() > 0.5) & (gt > 0);  // Check(): mask is defined
    for (int64_t i = 0; i < depth.size(0); ++i) AccumulateValidation(depth[i], gt[i], mask[i], &v);
  }
  if (v.samples > 0) {
    v.mae /= v.samples;
    v.within_2 /= v.samples;
    v.within_4 /= v.samples;
    v.within_8 /= v.samples;
  }
  model_->train();
  return v;
}

}  // namespace m3vs::train
