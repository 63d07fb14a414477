// The training loop of the paper (section 4.1.1): Adam, the halving schedule, the multi-metric
// loss on the normal-refined depth (or MVSNet's supervised L1), validation with depth metrics,
// atomic checkpoints, exact resume, NaN/Inf step skipping, SIGINT/SIGTERM checkpointing and
// optional data parallelism (m3vs::train::Distributed).
#pragma once

#include <ATen/core/Tensor.h>

#include <filesystem>
#include <functional>
#include <memory>
#include <optional>
#include <string>
#include <utility>
#include <vector>

#include "m3vs/geometry/views.h"
#include "m3vs/loss/multi_metric_loss.h"
#include "m3vs/loss/vgg16.h"
#include "m3vs/model/m3vsnet.h"
#include "m3vs/train/checkpoint.h"
#include "m3vs/train/distributed.h"
#include "m3vs/train/train_config.h"
#include "m3vs/train/train_step.h"
#include "m3vs/util/file_utils.h"

namespace m3vs::train {

// A deterministic stream of batches (on any device; the trainer moves them to its own; depth_gt
// for the supervised mode and validation): the order of an epoch depends only on the seed given to
// the source and `epoch`, so a resumed run sees exactly the batches it would have seen.
class BatchSource {
 public:
  virtual ~BatchSource() = default;
  virtual int64_t BatchesPerEpoch() const = 0;
  // Positions the stream at batch `first_batch` of `epoch`.
  virtual void StartEpoch(int64_t epoch, int64_t first_batch) = 0;
  // The next batch of the epoch, or nullopt at its end.
  virtual std::optional<geometry::ViewBatch> Next() = 0;
};

struct StepRecord {
  int64_t step = 0;  // optimiser steps taken after this one (1-based)
  int64_t epoch = 0;
  int64_t batch = 0;  // index within the epoch
  double lr = 0;
  double seconds = 0;                                   // wall time of the step
  bool skipped = false;                                 // non-finite loss: no update
  std::vector<std::pair<std::string, double>> scalars;  // "total", "photo", ...
};

// Depth metrics on the validation set (docs/fusion-and-evaluation.md): means of per-image
// values over pixels with GT; errors in scene units (mm for DTU).
struct ValidationRecord {
  int64_t epoch = 0;
  int64_t samples = 0;
  double mae = 0;
  // % of pixels with |error| <= 2, 4, 8 units (util/metrics.h WithinThreshold, as eval-depth).
  double within_2 = 0, within_4 = 0, within_8 = 0;
};

// Adds one image's metrics to `v` (sums; Validate divides by v->samples): `depth`, `gt` (H, W),
// `mask` (H, W) bool. Images with no pixel in `mask` are skipped.
void AccumulateValidation(const at::Tensor& depth,
                          const at::Tensor& gt,
                          const at::Tensor& mask,
                          ValidationRecord* v);

struct TrainSummary {
  int64_t steps_taken = 0;        // in this run (not counting a resumed checkpoint's)
  int64_t global_step = 0;        // total after this run
  int64_t nonfinite_skipped = 0;  // total
  bool interrupted = false;       // stopped by SIGINT/SIGTERM (a checkpoint was written)
  std::filesystem::path last_checkpoint;
  std::vector<StepRecord> steps;
  std::vector<ValidationRecord> validations;
};

class Trainer {
 public:
  // Builds the model, the VGG16 (from train.vgg_weights, or seeded random with a loud warning),
  // the loss and Adam. `distributed` may be null (one process); it must outlive the trainer.
  explicit Trainer(TrainConfig config, Distributed* distributed = nullptr);

  // Continues from a checkpoint file, or from the newest one in a directory.
  void Resume(const std::filesystem::path& checkpoint_or_dir);

  // Continues from the newest checkpoint in train.out_dir/checkpoints if there is one, else
  // leaves the fresh start; returns the checkpoint, or empty. The same command then serves the
  // first start and every restart, as torchrun --max_restarts re-runs it on every rank (the
  // folder must be shared by the ranks, as for Resume).
  std::filesystem::path ResumeLatest();

  // Trains until the schedule ends, train.max_steps is reached or a stop is requested.
  // Resume and Run first lock train.out_dir (util DirectoryLock, OUT/.m3vs.lock: a second trainer
  // into the folder fails with an IoError naming the holder's pid; held until destruction) and
  // remove the temporary files a killed run left there. Run then drops the rows of
  // metrics.jsonl/.csv and validation.jsonl past the position it starts from (a killed run's
  // steps after its last checkpoint, which it redoes; all rows for a fresh start), so the logs
  // always describe the steps that led to the current weights (docs/training.md).
  TrainSummary Run(BatchSource& train, BatchSource* val = nullptr);

  // Depth metrics of the current model over `val` (every batch must carry depth_gt).
  ValidationRecord Validate(BatchSource& val, int64_t epoch);

  // What the run trains on (ScanDataset::DescribeData lines): stored in every checkpoint.
  void SetDataDescription(std::string data);
  // The config, data and step count, as stored in model.ckpt (model::ReadCheckpointProvenance).
  std::string Provenance() const;

  model::M3vsNet& model() { return model_; }
  const TrainConfig& config() const { return config_; }
  const TrainState& state() const { return state_; }
  // Called after every step (tests, custom logging).
  std::function<void(const StepRecord&)> on_step;

  // Signal-safe stop request (installed for SIGINT and SIGTERM by InstallSignalHandlers).
  static void RequestStop();
  static void ClearStopRequest();
  static void InstallSignalHandlers();

 private:
  StepRecord Step(const geometry::ViewBatch& batch, int64_t epoch, int64_t index);
  void WriteCheckpoint(const std::string& name);
  void LogStep(const StepRecord& record);
  void LockOutput();
  void TrimLogs();
  bool IsMain() const { return !distributed_ || distributed_->is_main(); }

  TrainConfig config_;
  Distributed* distributed_;
  c10::Device device_;
  model::M3vsNet model_{nullptr};
  loss::Vgg16 vgg_{nullptr};
  std::unique_ptr<loss::MultiMetricLoss> loss_;
  std::unique_ptr<torch::optim::Optimizer> optimizer_;
  TrainState state_;
  int64_t consecutive_nonfinite_ = 0;
  std::filesystem::path last_checkpoint_;
  std::vector<std::string> csv_columns_;
  std::unique_ptr<DirectoryLock> lock_;
};

}  // namespace m3vs::train
