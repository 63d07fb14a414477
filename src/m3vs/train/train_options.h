// Options of `m3vs train` (paper section 4.1.1 for the defaults). Config keys are "train.*" and
// "data.*" (see docs/training.md); "loss.*" go to m3vs::loss, "model.*" to m3vs::model.
#pragma once

#include <cstdint>
#include <string>
#include <vector>

#include "m3vs/geometry/views.h"
#include "m3vs/train/lr_schedule.h"

namespace m3vs::train {

enum class TrainMode {
  kUnsupervised,  // the multi-metric loss (the paper)
  kSupervised,    // L1 on GT depth (MVSNet), for the comparison the paper draws
};

// Which depth the unsupervised loss sees.
enum class LossDepth {
  kRefined,  // the normal-depth-refined depth (paper Fig. 2: U-Net -> normal-depth -> loss)
  kInitial,  // the soft-argmin depth (the release: its refinement never reaches the loss)
};

std::string ToString(LossDepth d);  // "refined", "initial"
std::string ToString(TrainMode m);  // "unsupervised", "supervised"

struct TrainOptions {
  TrainMode mode = TrainMode::kUnsupervised;
  int64_t epochs = 10;      // paper: 10
  LrScheduleOptions lr;     // paper: 1e-3, halved every two epochs
  double adam_beta1 = 0.9;  // release: torch.optim.Adam defaults
  double adam_beta2 = 0.999;
  double adam_eps = 1e-8;
  double weight_decay = 0.0;
  uint64_t seed = 1;                // release: torch.manual_seed(1)
  int64_t checkpoint_every = 1000;  // optimiser steps between step checkpoints (0: epochs only)
  int64_t max_steps = 0;            // stop after this many steps in total (0: full schedule)
  double max_minutes = 0;           // stop (with a checkpoint) after this much wall time in this
                                    // run (0: no limit); `m3vs adapt --minutes`
  std::string init_weights;         // start from these model weights (a model or training
                                    // checkpoint, or a release state dict); empty: random init
  int64_t max_consecutive_nonfinite = 20;      // NaN/Inf losses in a row before training stops
  int64_t log_every = 1;                       // steps between metric rows (JSONL/CSV)
  LossDepth loss_depth = LossDepth::kRefined;  // needs model.normal_depth; else initial is used
  int64_t threads = 0;                         // intra-op threads, 0 = every core
  std::string out_dir = "runs/m3vs";
  std::string vgg_weights;     // torchvision VGG16 state dict; empty = seeded random VGG16
  std::string device = "cpu";  // "cpu", "cuda", "cuda:N"
  // Under torchrun: seconds each collective and the rendezvous wait for the other ranks before
  // this rank stops with an error naming the operation (train/distributed.h).
  int64_t distributed_timeout_s = 120;

  void Check() const;
  std::string ToString() const;
};

// How data.root is read: data::DatasetFormat (data/open_dataset.h), mirrored here because train
// builds without the data module.
enum class DataFormat { kAuto, kDtu, kScans, kBlendedMvs };
DataFormat ParseDataFormat(const std::string& name);  // "auto", "dtu", "scans", "blendedmvs"
std::string ToString(DataFormat f);

// Where and how to read training data (interpreted by the caller that builds the BatchSource).
struct DataOptions {
  std::string root;                // DTU training layout folder (or a scan collection);
                                   // may be empty when `scans` is set
  std::vector<std::string> scans;  // scan folders or collections (real photographs, imports),
                                   // mixed with `root`'s samples
  double scans_weight = 0.5;       // share of each epoch drawn from `scans` when both are set
  int64_t crop_width = 0;          // train on crops of the scans' images (0 = whole images)
  int64_t crop_height = 0;
  int64_t crops_per_view = 1;  // crop windows per reference view (seeded by train.seed)
  // How root is read; kAuto: told by its layout (a DTU training layout or scan folders).
  DataFormat format = DataFormat::kAuto;
  // Scan lists (data/open_dataset.h FindListFile): the path as given (absolute, or relative to
  // the current directory) if it exists, else relative to root; any file name.
  std::string train_list = "train.txt";
  std::string val_list = "val.txt";  // empty or not found: no validation
  int64_t batch_size = 4;            // paper: 4 (over 4 GPUs); global batch under DDP
  // data.views (paper: one reference + two sources), data.num_depth (D) and data.interval_scale
  // (release: 1.06, 2.5 mm * 1.06 = 2.65 mm for DTU).
  geometry::ViewOptions view;
  int64_t val_views = 3;
  int64_t max_width = 0;  // resize so the image fits (0 = keep)
  int64_t max_height = 0;
  int64_t workers = 2;          // loader threads
  int64_t max_val_samples = 0;  // 0 = the whole val list
  bool shuffle = true;

  void Check() const;
  std::string ToString() const;
};

}  // namespace m3vs::train
