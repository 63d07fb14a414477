// Self-supervised adaptation to one scene (`m3vs adapt`): the multi-metric loss over the scan's
// own views, starting from a trained model, with no ground truth. The promise of an unsupervised
// method: it can learn from the very scene the user wants reconstructed.
//
// Each step is one reference view and its first V - 1 pair.txt sources, cropped to
// crop_width x crop_height at the images' own scale (the same window in every view; 64 windows
// per view an epoch, drawn from a generator seeded by `seed`, whatever the bound, so a rerun
// with a larger --steps continues exactly what one longer run would have done). Adam at a constant
// `lr`. Bounded by `steps` (total, counting a resumed run's) and/or `minutes` (this run).
// Checkpoints go to `work_dir`; a run finds the newest one there and continues it, so an
// interrupted adaptation (Ctrl-C, SIGTERM: the current step finishes and a checkpoint is written)
// resumes where it stopped. Not part of the LibTorch-only build (it reads scans through the data
// module).
#pragma once

#include <cstdint>
#include <filesystem>
#include <string>

#include "m3vs/geometry/views.h"
#include "m3vs/loss/loss_options.h"
#include "m3vs/model/m3vsnet.h"

namespace m3vs::train {

struct AdaptOptions {
  int64_t steps = 150;                      // total steps (0: bounded by minutes only)
  double minutes = 0;                       // wall time of this run (0: bounded by steps only)
  geometry::ViewOptions view{3, 192, 1.0};  // V, D and the interval's scale
  int crop_width = 384, crop_height = 256;  // 0: whole images
  double lr = 1e-4;
  model::Precision precision = model::Precision::kAuto;
  std::string vgg_weights;  // torchvision VGG16 (tools/export_vgg16.py): enables the feature loss
  std::filesystem::path work_dir;  // default: OUT + ".work"
  bool resume = true;              // continue from work_dir's newest checkpoint
  uint64_t seed = 1;
  int checkpoint_every = 25;
  int threads = 0;

  void Check() const;
  std::string ToString() const;
};

struct AdaptReport {
  int64_t steps = 0;        // taken in this run
  int64_t total_steps = 0;  // including a resumed run's
  double seconds = 0;
  double first_loss = 0, last_loss = 0;  // means over the first / last 10 steps of this run
  bool interrupted = false;
  std::filesystem::path checkpoint;  // the adapted model (OUT)
};

// The loss of adaptation: the paper's pixel-wise terms, plus the feature-wise term when
// `vgg_weights` is given.
loss::LossOptions AdaptLoss(const AdaptOptions& options);

// Fine-tunes `checkpoint` on `scan` and writes the adapted model to `out` (atomically, with its
// provenance). DataError naming the scan and view for a scan without usable source views or
// with an empty depth range.
AdaptReport AdaptToScan(const std::filesystem::path& scan,
                        const std::filesystem::path& checkpoint,
                        const std::filesystem::path& out,
                        const AdaptOptions& options);

}  // namespace m3vs::train
