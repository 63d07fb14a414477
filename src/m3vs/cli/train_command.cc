// m3vs train --config FILE [--set key=value ...] [--resume PATH | --auto-resume]
#include <CLI/CLI.hpp>

#include <cstdio>
#include <fstream>
#include <memory>
#include <sstream>

#include "m3vs/cli/commands.h"
#include "m3vs/cli/flags.h"
#include "m3vs/io/config_file.h"
#include "m3vs/io/image.h"
#include "m3vs/io/visualize.h"
#include "m3vs/train/dataset_source.h"
#include "m3vs/train/distributed.h"
#include "m3vs/train/trainer.h"
#include "m3vs/train/training_data.h"
#include "m3vs/util/errors.h"
#include "m3vs/util/file_utils.h"
#include "m3vs/util/logging.h"

namespace m3vs::cli {
namespace {

namespace fs = std::filesystem;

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
  CLI::App app =
      MakeApp("train",
              "Train M3VSNet without ground-truth depth (or supervised, for comparison).",
              "--config configs/paper.json --set data.root=data/dtu_training --set "
              "train.out_dir=runs/paper");
  std::string config_path, resume;
  std::vector<std::string> overrides;
  app.add_option("--config", config_path, "JSON, YAML or TOML config (see configs/)")
      ->check(CLI::ExistingFile);
  app.add_option("--set", overrides, "key=value overrides, e.g. --set train.epochs=2");
  bool auto_resume = false;
  auto* resume_option =
      app.add_option("--resume", resume, "checkpoint file, or a run's checkpoints/ folder");
  app.add_flag("--auto-resume",
               auto_resume,
               "resume from the newest checkpoint in train.out_dir/checkpoints if there is one, "
               "else start fresh: one command for the first start and every restart (torchrun "
               "--max_restarts)")
      ->excludes(resume_option);
  if (const int code = Parse(app, argc, argv); code >= 0) return code;

  io::FlatConfig values;
  if (!config_path.empty()) values = io::ReadConfigFile(config_path);
  io::ApplyOverrides(overrides, &values);
  train::TrainConfig config;
  train::ApplyTrainConfig(values, &config);

  std::unique_ptr<train::Distributed> dist;
  if (auto env = train::DistributedEnvFromEnvironment()) {
    train::DistributedOptions d;
    if (config.train.device.rfind("cuda", 0) == 0) d.backend = train::DistributedBackend::kNccl;
    d.timeout = std::chrono::seconds(config.train.distributed_timeout_s);
    dist = std::make_unique<train::Distributed>(*env, d);
    if (!dist->is_main()) SetLogLevel(LogLevel::kWarning);
    LogInfo("data-parallel training: " + std::to_string(env->world_size) + " ranks");
  }

  LogInfo("config:\n" + config.ToString());
  const train::TrainingData train_data = train::MakeTrainingData(config);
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
  if (const auto val_data = train::MakeValidationData(config)) {
    const auto& val_set = val_data->dataset;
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
  if (auto_resume) trainer.ResumeLatest();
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
          "validation (epoch %lld, %lld samples): MAE %.3f, <=2 %.1f%%, <=4 %.1f%%, <=8 %.1f%%\n",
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
