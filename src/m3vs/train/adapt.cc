#include "m3vs/train/adapt.h"

#include <algorithm>
#include <cmath>
#include <numeric>
#include <sstream>

#include "m3vs/data/scan_dataset.h"
#include "m3vs/model/checkpoint.h"
#include "m3vs/model/model_file.h"
#include "m3vs/train/checkpoint.h"
#include "m3vs/train/dataset_source.h"
#include "m3vs/train/trainer.h"
#include "m3vs/util/errors.h"
#include "m3vs/util/file_utils.h"
#include "m3vs/util/logging.h"
#include "m3vs/util/system.h"

namespace m3vs::train {

namespace fs = std::filesystem;

namespace {
constexpr int kAdaptCropsPerView = 64;  // an epoch: 64 windows of every reference view
}  // namespace

void AdaptOptions::Check() const {
  CheckArg(steps >= 0 && minutes >= 0, "adapt: --steps and --minutes must be >= 0");
  CheckArg(steps > 0 || minutes > 0, "adapt: give --steps or --minutes (or both)");
  view.Check();
  CheckArg(view.num_views >= 2, "adapt: views must be at least 2");
  CheckArg(view.num_depth >= 8 && view.num_depth % 8 == 0,
           "adapt: num_depth must be a multiple of 8");
  CheckArg(lr > 0, "adapt: lr must be positive");
  CheckArg(crop_width >= 0 && crop_height >= 0, "adapt: crop sizes must be >= 0");
  CheckArg(precision != model::Precision::kFloat16, "adapt: fp16 is for inference only");
  CheckArg(checkpoint_every > 0, "adapt: checkpoint_every must be positive");
}

std::string AdaptOptions::ToString() const {
  std::ostringstream os;
  os << "steps=" << steps << " minutes=" << minutes << " " << view.ToString()
     << " crop=" << crop_width << "x" << crop_height << " lr=" << lr
     << " precision=" << model::ToString(precision)
     << " vgg=" << (vgg_weights.empty() ? "none (pixel-wise loss)" : vgg_weights)
     << " work=" << work_dir.string() << " seed=" << seed;
  return os.str();
}

loss::LossOptions AdaptLoss(const AdaptOptions& options) {
  loss::LossOptions l;  // the paper's weights
  l.feature.enabled = !options.vgg_weights.empty();
  return l;
}

AdaptReport AdaptToScan(const fs::path& scan,
                        const fs::path& checkpoint,
                        const fs::path& out,
                        const AdaptOptions& options_in) {
  AdaptOptions options = options_in;
  if (options.work_dir.empty()) options.work_dir = out.string() + ".work";
  options.Check();
  RequireFile(checkpoint);
  // The model's identity comes from the checkpoint; precision is this run's choice.
  const model::M3vsNet start = model::LoadAnyModel(checkpoint);

  TrainConfig c;
  c.model = start->options();
  c.model.precision = options.precision;
  c.loss = AdaptLoss(options);
  c.train.init_weights = checkpoint.string();
  c.train.lr.base_lr = options.lr;
  c.train.lr.milestones.clear();
  c.train.seed = options.seed;
  c.train.max_steps = options.steps;
  c.train.max_minutes = options.minutes;
  c.train.checkpoint_every = options.checkpoint_every;
  c.train.threads = options.threads;
  c.train.out_dir = options.work_dir.string();
  c.train.vgg_weights = options.vgg_weights;
  c.data.scans = {scan.string()};
  c.data.batch_size = 1;
  c.data.view = options.view;
  c.data.crop_width = options.crop_width;
  c.data.crop_height = options.crop_height;
  c.data.workers = 1;

  data::ScanDatasetOptions d;
  d.scans = {scan};
  static_cast<geometry::ViewOptions&>(d.views) = options.view;
  d.views.load_depth_gt = false;
  d.views.resolution.crop_width = options.crop_width;
  d.views.resolution.crop_height = options.crop_height;
  d.crop_seed = options.seed;
  // A fixed number of windows per view, independent of --steps, so that a rerun with a larger
  // bound continues exactly the run a single longer one would have made.
  d.crops_per_view = kAdaptCropsPerView;
  c.data.crops_per_view = d.crops_per_view;
  auto dataset = std::make_shared<data::ScanDataset>(d);
  c.train.epochs = 1000000;  // bounded by steps / minutes
  c.Check();

  DatasetSourceOptions so;
  so.batch_size = 1;
  so.seed = options.seed;
  so.workers = 1;
  DatasetSource source(dataset, so);
  Trainer trainer(c);
  trainer.SetDataDescription(dataset->DescribeData());
  if (options.resume) {
    const fs::path latest = LatestCheckpoint(options.work_dir / "checkpoints");
    if (!latest.empty()) trainer.Resume(latest);
  }
  LogInfo("adapting " + checkpoint.string() + " to " + scan.string() + ": " + options.ToString());
  const TrainSummary s = trainer.Run(source);

  AdaptReport r;
  r.steps = s.steps_taken;
  r.total_steps = s.global_step;
  r.interrupted = s.interrupted;
  for (const auto& step : s.steps) r.seconds += step.seconds;
  auto mean_loss = [&](size_t from, size_t to) {
    double sum = 0;
    int n = 0;
    for (size_t k = from; k < to; ++k) {
      if (s.steps[k].skipped || s.steps[k].scalars.empty()) continue;
      sum += s.steps[k].scalars.front().second;
      ++n;
    }
    return n ? sum / n : NAN;
  };
  const size_t n = s.steps.size(), w = std::min<size_t>(10, n);
  r.first_loss = mean_loss(0, w);
  r.last_loss = mean_loss(n - w, n);
  model::SaveCheckpoint(out,
                        trainer.model(),
                        "adapted by m3vs adapt to " + scan.string() + "\n" + trainer.Provenance());
  r.checkpoint = out;
  return r;
}

}  // namespace m3vs::train
