// m3vs train --config FILE [--set key=value ...] [--resume PATH]
#include <CLI/CLI.hpp>

#include <cstdio>
#include <fstream>
#include <memory>
#include <sstream>

#include "m3vs/cli/commands.h"
#include "m3vs/data/dtu_dataset.h"
#include "m3vs/data/mixed_dataset.h"
#include "m3vs/data/scan_dataset.h"
#include "m3vs/io/config_file.h"
#include "m3vs/io/image.h"
#include "m3vs/io/layout.h"
#include "m3vs/io/visualize.h"
#include "m3vs/train/dataset_source.h"
#include "m3vs/train/distributed.h"
#include "m3vs/train/trainer.h"
#include "m3vs/util/errors.h"
#include "m3vs/util/file_utils.h"
#include "m3vs/util/logging.h"

namespace m3vs::cli {
namespace {

namespace fs = std::filesystem;

// The samples of data.root for one split ("train.txt" -> split "train"): a DTU training layout,
// or a scan folder or collection.
std::shared_ptr<data::MvsDataset> OpenRoot(const train::TrainConfig& c,
                                           const data::ViewOptions& v,
                                           const std::string& list) {
  const fs::path root = c.data.root;
  const io::LayoutKind kind = io::DetectLayout(root);
  if (kind == io::LayoutKind::kTraining) {
    data::DtuTrainingOptions o;
    o.root = root;
    o.split = fs::path(list).stem().string();
    o.views = v;
    return std::make_shared<data::DtuTrainingDataset>(o);
  }
  if (kind == io::LayoutKind::kScan || kind == io::LayoutKind::kScanCollection) {
    data::ScanDatasetOptions o;
    o.scans = {root};
    o.views = v;
    return std::make_shared<data::ScanDataset>(o);
  }
  throw DataError(root.string() +
                  ": not a DTU training layout nor a scan folder (m3vs inspect "
                  "tells what is wrong)");
}

struct TrainData {
  std::shared_ptr<data::MvsDataset> dataset;
  std::string description;  // recorded in the checkpoints
};

// data.root and/or data.scans (crops of the scans' images when data.crop_* are set), mixed with
// data.scans_weight when both are given.
TrainData MakeDataset(const train::TrainConfig& c, const std::string& list, int views) {
  data::ViewOptions v;
  v.num_views = views;
  v.num_depths = static_cast<int>(c.data.num_depth);
  v.interval_scale = c.data.interval_scale;
  v.resolution.max_width = static_cast<int>(c.data.max_width);
  v.resolution.max_height = static_cast<int>(c.data.max_height);
  TrainData out;
  std::shared_ptr<data::MvsDataset> root;
  if (!c.data.root.empty()) {
    root = OpenRoot(c, v, list);
    out.description = c.data.root + ": " + std::to_string(root->size()) + " samples\n";
  }
  if (c.data.scans.empty()) {
    out.dataset = root;
    return out;
  }
  data::ScanDatasetOptions o;
  for (const auto& s : c.data.scans) o.scans.push_back(s);
  o.views = v;
  o.views.load_depth_gt = false;  // unsupervised: the scans need no GT
  o.views.resolution.crop_width = static_cast<int>(c.data.crop_width);
  o.views.resolution.crop_height = static_cast<int>(c.data.crop_height);
  o.crops_per_view = static_cast<int>(c.data.crops_per_view);
  o.crop_seed = c.train.seed;
  auto scans = std::make_shared<data::ScanDataset>(o);
  out.description += scans->DescribeData();
  if (!root) {
    out.dataset = scans;
    return out;
  }
  auto mixed = std::make_shared<data::MixedDataset>(std::vector<data::MixedDataset::Part>{
      {root, 1.0 - c.data.scans_weight}, {scans, c.data.scans_weight}});
  out.description += "mixed: " + std::to_string(mixed->CountOf(0)) + " + " +
                     std::to_string(mixed->CountOf(1)) + " samples per epoch\n";
  out.dataset = mixed;
  return out;
}

void WriteLossCurve(const train::TrainSummary& s, const fs::path& path) {
  if (s.steps.empty()) return;
  std::vector<io::ChartSeries> series;
  for (size_t k = 0; k < s.steps.front().scalars.size() && k < 6; ++k) {
    io::ChartSeries c;
    c.name = s.steps.front().scalars[k].first;
    for (const auto& r : s.steps) {
      if (r.skipped || k >= r.scalars.size()) continue;
      c.x.push_back(static_cast<double>(r.step));
      c.y.push_back(r.scalars[k].second);
    }
    series.push_back(std::move(c));
  }
  io::ChartOptions o;
  o.title = "m3vs training loss";
  o.log_y = true;
  io::WriteImage(path, io::DrawLineChart(series, o));
}

}  // namespace

int RunTrainCommand(int argc, char** argv) {
  CLI::App app{"Train M3VSNet without ground-truth depth (or supervised, for comparison)."};
  std::string config_path, resume;
  std::vector<std::string> overrides;
  app.add_option("--config", config_path, "JSON, YAML or TOML config (see configs/)")
      ->check(CLI::ExistingFile);
  app.add_option("--set", overrides, "key=value overrides, e.g. --set train.epochs=2");
  app.add_option("--resume", resume, "checkpoint file, or a run's checkpoints/ folder");
  CLI11_PARSE(app, argc, argv);

  io::FlatConfig values;
  if (!config_path.empty()) values = io::ReadConfigFile(config_path);
  io::ApplyOverrides(overrides, &values);
  train::TrainConfig config;
  train::ApplyTrainConfig(values, &config);

  std::unique_ptr<train::Distributed> dist;
  if (auto env = train::DistributedEnvFromEnvironment()) {
    train::DistributedOptions d;
    if (config.train.device.rfind("cuda", 0) == 0) d.backend = train::DistributedBackend::kNccl;
    dist = std::make_unique<train::Distributed>(*env, d);
    if (!dist->is_main()) SetLogLevel(LogLevel::kWarning);
    LogInfo("data-parallel training: " + std::to_string(env->world_size) + " ranks");
  }

  LogInfo("config:\n" + config.ToString());
  const TrainData train_data =
      MakeDataset(config, config.data.train_list, static_cast<int>(config.data.views));
  const auto& train_set = train_data.dataset;
  train::DatasetSourceOptions so;
  so.batch_size = config.data.batch_size;
  so.shuffle = config.data.shuffle;
  so.seed = config.train.seed;
  so.workers = config.data.workers;
  so.rank = dist ? dist->rank() : 0;
  so.world_size = dist ? dist->world_size() : 1;
  train::DatasetSource train_source(train_set, so);
  LogInfo(std::to_string(train_set->size()) + " training samples, " +
          std::to_string(train_source.BatchesPerEpoch()) + " batches per epoch");

  std::unique_ptr<train::DatasetSource> val_source;
  const fs::path val_list = fs::path(config.data.root) / config.data.val_list;
  if (!config.data.root.empty() && !config.data.val_list.empty() && fs::exists(val_list)) {
    train::TrainConfig val_config = config;
    val_config.data.scans.clear();  // validation needs GT depth: data.root's val split only
    auto val_set =
        MakeDataset(val_config, config.data.val_list, static_cast<int>(config.data.val_views))
            .dataset;
    train::DatasetSourceOptions vo = so;
    vo.batch_size = 1;
    vo.rank = 0;
    vo.world_size = 1;
    vo.shuffle = false;
    vo.max_samples = config.data.max_val_samples;
    val_source = std::make_unique<train::DatasetSource>(val_set, vo);
  }

  train::Trainer trainer(config, dist.get());
  if (!resume.empty()) trainer.Resume(resume);
  trainer.SetDataDescription(train_data.description);
  train::Trainer::InstallSignalHandlers();
  const train::TrainSummary s = trainer.Run(train_source, val_source.get());
  if (!dist || dist->is_main()) {
    const fs::path out = config.train.out_dir;
    WriteLossCurve(s, out / "loss_curve.png");
    std::printf("steps %lld (total %lld), non-finite skipped %lld%s\n",
                static_cast<long long>(s.steps_taken),
                static_cast<long long>(s.global_step),
                static_cast<long long>(s.nonfinite_skipped),
                s.interrupted ? ", interrupted" : "");
    if (!s.validations.empty()) {
      const auto& v = s.validations.back();
      std::printf(
          "validation (epoch %lld, %lld samples): MAE %.3f, <2 %.1f%%, <4 %.1f%%, <8 %.1f%%\n",
          static_cast<long long>(v.epoch),
          static_cast<long long>(v.samples),
          v.mae,
          v.within_2,
          v.within_4,
          v.within_8);
    }
    std::printf("checkpoint: %s\nmetrics: %s\n",
                s.last_checkpoint.c_str(),
                (out / "metrics.jsonl").c_str());
  }
  return s.interrupted ? 130 : 0;
}

}  // namespace m3vs::cli
