#include "m3vs/train/trainer.h"

#include <ATen/ATen.h>
#include <gtest/gtest.h>
#include <unistd.h>

#include <cerrno>
#include <cmath>
#include <cstring>
#include <fstream>
#include <map>
#include <regex>

#include "m3vs/model/checkpoint.h"
#include "m3vs/train/train_config.h"
#include "m3vs/util/errors.h"
#include "m3vs/util/file_utils.h"

#include "tests/testing.h"

namespace m3vs::train {
namespace {

// A textured plane at z = 600 seen by V cameras translated along x: images rendered
// analytically (ray-plane intersection, texture by bilinear lookup), so every batch is exact.
class PlaneSource : public BatchSource {
 public:
  PlaneSource(int64_t batches, int64_t size, bool poison = false)
      : batches_(batches), size_(size), poison_(poison) {}
  int64_t BatchesPerEpoch() const override { return batches_; }
  void StartEpoch(int64_t epoch, int64_t first) override {
    epoch_ = epoch;
    next_ = first;
  }
  std::optional<geometry::ViewBatch> Next() override {
    if (next_ >= batches_) return std::nullopt;
    return Make(epoch_ * 1000 + next_++);
  }

 private:
  geometry::ViewBatch Make(int64_t id) const {
    const int64_t V = 3, H = size_, W = size_, D = 8;
    auto gen = at::make_generator<at::CPUGeneratorImpl>(static_cast<uint64_t>(id));
    const at::Tensor texture = at::rand({1, 3, 32, 32}, gen);
    const double f = 0.9 * W, cx = (W - 1) / 2.0, cy = (H - 1) / 2.0, z0 = 600;
    at::Tensor K = at::tensor({f, 0.0, cx, 0.0, f, cy, 0.0, 0.0, 1.0}, at::kFloat).view({3, 3});
    std::vector<at::Tensor> imgs, Es;
    for (int64_t v = 0; v < V; ++v) {
      const double tx = -20.0 * v;  // camera centre at x = 20 v (world -> camera t = -C)
      at::Tensor E = at::eye(4, at::kFloat);
      E[0][3] = tx;
      Es.push_back(E);
      // Pixel (u, r) sees world x = (u - cx) z0 / f - tx on the plane.
      const at::Tensor u = at::arange(W, at::kFloat), r = at::arange(H, at::kFloat);
      const at::Tensor xw = (u - cx) * z0 / f - tx, yw = (r - cy) * z0 / f;
      const double half = 0.8 * z0;  // texture spans [-half, half] mm
      auto gx = (xw / half).view({1, W}).expand({H, W});
      auto gy = (yw / half).view({H, 1}).expand({H, W});
      auto grid = at::stack({gx, gy}, -1).unsqueeze(0);
      imgs.push_back(at::grid_sampler(texture, grid, 0, 1, true)[0]);
    }
    geometry::ViewBatch b;
    b.images = at::stack(imgs).unsqueeze(0);
    if (poison_) b.images.fill_(NAN);
    b.intrinsics = K.unsqueeze(0).expand({V, 3, 3}).unsqueeze(0).contiguous();
    b.extrinsics = at::stack(Es).unsqueeze(0);
    b.depth_values = (at::arange(D, at::kFloat) * 20 + 530).unsqueeze(0);
    b.depth_gt = at::full({1, H / 4, W / 4}, z0);
    b.mask = at::ones({1, H / 4, W / 4});
    return b;
  }

  int64_t batches_, size_;
  bool poison_;
  int64_t epoch_ = 0, next_ = 0;
};

TrainConfig SmallConfig(const std::filesystem::path& out) {
  TrainConfig c;
  ApplyTrainConfig({{"data.root", "unused"},
                    {"data.num_depth", "8"},
                    {"train.out_dir", out.string()},
                    {"train.epochs", "2"},
                    {"train.checkpoint_every", "0"},
                    {"train.threads", "2"}},
                   &c);
  return c;
}

std::vector<double> Totals(const TrainSummary& s) {
  std::vector<double> t;
  for (const auto& r : s.steps) t.push_back(r.scalars.at(0).second);
  return t;
}

// Training's "within t" uses the same boundary as eval-depth (|err| <= t, util/metrics.h): errors
// of exactly 2, 4 and 8 count (the old "<" did not), masked pixels and empty images do not.
TEST(Validation, WithinIncludesTheThresholdLikeEvalDepth) {
  const at::Tensor gt = at::full({1, 6}, 500.0f);
  const at::Tensor depth = gt + at::tensor({0.f, 2.f, -4.f, 8.f, 8.5f, 100.f}).view({1, 6});
  at::Tensor mask = at::ones({1, 6}, at::kBool);
  mask[0][5] = false;
  ValidationRecord v;
  AccumulateValidation(depth, gt, mask, &v);
  AccumulateValidation(depth, gt, at::zeros({1, 6}, at::kBool), &v);  // skipped
  EXPECT_EQ(v.samples, 1);
  EXPECT_DOUBLE_EQ(v.mae, (0 + 2 + 4 + 8 + 8.5) / 5);
  EXPECT_DOUBLE_EQ(v.within_2, 100.0 * 2 / 5);
  EXPECT_DOUBLE_EQ(v.within_4, 100.0 * 3 / 5);
  EXPECT_DOUBLE_EQ(v.within_8, 100.0 * 4 / 5);
}

// configs/release.json: the loss sees the initial depth (the release's refinement never reaches
// its loss) and the release's "sampled value > 0" masks; the paper config sees the refined one.
TEST(TrainConfig, ReleaseConfigFeedsTheInitialDepthToTheLoss) {
  const std::string text = ReadFileToString(testing::SourceDir() / "configs" / "release.json");
  std::map<std::string, std::string> values;  // flat scalars only (release.json has no arrays)
  const std::regex pair(R"re("([^"]+)"\s*:\s*"?([^",\n]*)"?)re");
  for (std::sregex_iterator it(text.begin(), text.end(), pair), end; it != end; ++it)
    values[(*it)[1]] = (*it)[2];
  TrainConfig release;
  release.data.root = "unused";
  ApplyTrainConfig(values, &release);
  EXPECT_EQ(release.train.loss_depth, LossDepth::kInitial);
  EXPECT_EQ(release.loss.valid_mask, loss::ValidMask::kRelease);
  EXPECT_TRUE(release.model.normal_depth);  // computed (and logged), but not what the loss sees
  EXPECT_EQ(release.model.normal_depth_variant, model::NormalDepthVariant::kRelease);
  model::M3vsNetOutput out;
  out.depth = at::full({1, 4, 4}, 500.0f);
  out.refined_depth = at::full({1, 4, 4}, 510.0f);
  EXPECT_TRUE(SelectLossDepth(out, release.train).is_same(out.depth));
  TrainOptions paper;
  EXPECT_TRUE(SelectLossDepth(out, paper).is_same(out.refined_depth));
  paper.mode = TrainMode::kSupervised;
  EXPECT_TRUE(SelectLossDepth(out, paper).is_same(out.depth));
}

TEST(TrainConfig, AppliesKeysAndRejectsUnknownOnes) {
  TrainConfig c;
  ApplyTrainConfig({{"data.root", "/d"},
                    {"train.lr_milestones", "2,4"},
                    {"train.mode", "supervised"},
                    {"model.feature_net", "plain"},
                    {"loss.ssim.enabled", "false"},
                    {"train.distributed_timeout_s", "7"}},
                   &c);
  EXPECT_EQ(c.train.lr.milestones, (std::vector<int>{2, 4}));
  EXPECT_EQ(c.train.distributed_timeout_s, 7);
  EXPECT_THROW(ApplyTrainConfig({{"data.root", "/d"}, {"train.distributed_timeout_s", "0"}}, &c),
               InvalidArgument);
  EXPECT_EQ(c.train.mode, TrainMode::kSupervised);
  EXPECT_EQ(c.model.feature_net, model::FeatureNetKind::kPlain);
  EXPECT_FALSE(c.loss.ssim.enabled);
  EXPECT_THROW(ApplyTrainConfig({{"data.root", "/d"}, {"train.lrr", "1"}}, &c), InvalidArgument);
  EXPECT_THROW(ApplyTrainConfig({{"data.root", "/d"}, {"model.depth", "1"}}, &c), InvalidArgument);
  EXPECT_THROW(ApplyTrainConfig({{"data.root", "/d"}, {"data.num_depth", "12"}}, &c),
               InvalidArgument);
}

// Stopping after 2 steps and resuming gives the same losses as never stopping.
TEST(Trainer, ResumeMatchesAnUninterruptedRun) {
  const auto dir = testing::CreateTestDir();
  PlaneSource source(/*batches=*/3, /*size=*/64);
  TrainConfig a_config = SmallConfig(dir / "a");
  a_config.train.max_steps = 5;
  Trainer a(a_config);
  const std::vector<double> full = Totals(a.Run(source));
  ASSERT_EQ(full.size(), 5u);

  // ResumeLatest (m3vs train --auto-resume): a fresh start in an empty folder, then the newest
  // checkpoint there.
  TrainConfig b_config = SmallConfig(dir / "b");
  b_config.train.max_steps = 2;
  TrainSummary first;
  {
    Trainer b(b_config);  // holds the folder's lock until it is destroyed
    EXPECT_TRUE(b.ResumeLatest().empty());
    first = b.Run(source);
  }
  ASSERT_EQ(first.steps.size(), 2u);
  ASSERT_TRUE(std::filesystem::exists(first.last_checkpoint));
  b_config.train.max_steps = 5;
  Trainer resumed(b_config);
  EXPECT_EQ(resumed.ResumeLatest(), first.last_checkpoint);
  const std::vector<double> rest = Totals(resumed.Run(source));
  ASSERT_EQ(rest.size(), 3u);  // steps 3..5, crossing the epoch boundary
  for (size_t i = 0; i < rest.size(); ++i) EXPECT_NEAR(rest[i], full[2 + i], 1e-5) << i;
  EXPECT_NE(full[0], full[4]);  // it trained
  // Metrics were written for every step, the resumed run appending.
  std::ifstream csv(dir / "b" / "metrics.csv");
  int lines = 0;
  for (std::string l; std::getline(csv, l);) ++lines;
  EXPECT_EQ(lines, 1 + 5);
}

TEST(Trainer, IncompatibleCheckpointIsRejected) {
  const auto dir = testing::CreateTestDir();
  PlaneSource source(1, 64);
  TrainConfig c = SmallConfig(dir);
  c.train.max_steps = 1;
  Trainer(c).Run(source);
  c.model.feature_net = model::FeatureNetKind::kPlain;
  Trainer other(c);
  EXPECT_THROW(other.Resume(dir / "checkpoints"), CheckpointError);
}

TEST(Trainer, NonFiniteLossesAreSkippedThenStopTraining) {
  const auto dir = testing::CreateTestDir();
  PlaneSource poisoned(5, 64, /*poison=*/true);
  TrainConfig c = SmallConfig(dir);
  c.train.max_consecutive_nonfinite = 3;
  Trainer t(c);
  int skipped = 0;
  t.on_step = [&](const StepRecord& r) { skipped += r.skipped; };
  EXPECT_THROW(t.Run(poisoned), Error);
  EXPECT_EQ(skipped, 2);  // the third one throws
  EXPECT_EQ(t.state().global_step, 0);
}

TEST(Trainer, StopRequestWritesACheckpoint) {
  const auto dir = testing::CreateTestDir();
  PlaneSource source(4, 64);
  Trainer t(SmallConfig(dir));
  t.on_step = [](const StepRecord& r) {
    if (r.step == 2) Trainer::RequestStop();
  };
  const TrainSummary s = t.Run(source);
  Trainer::ClearStopRequest();
  EXPECT_TRUE(s.interrupted);
  EXPECT_EQ(s.global_step, 2);
  const TrainState state = ReadTrainState(s.last_checkpoint);
  EXPECT_EQ(state.global_step, 2);
  EXPECT_EQ(state.step_in_epoch, 2);
  EXPECT_NE(state.vgg_source.find("random"), std::string::npos);
}

// init_weights starts from another run's weights (not its optimiser), and the model checkpoint
// records the config, the data and where the weights came from; max_minutes bounds a run.
TEST(Trainer, InitWeightsProvenanceAndTimeBound) {
  const auto dir = testing::CreateTestDir();
  PlaneSource source(3, 64);
  TrainConfig a = SmallConfig(dir / "a");
  a.train.max_steps = 2;
  Trainer first(a);
  first.SetDataDescription("plane: 3 samples (analytic)\n");
  first.Run(source);
  const auto first_ckpt = dir / "a" / "model.ckpt";
  const std::string provenance = model::ReadCheckpointProvenance(first_ckpt);
  EXPECT_NE(provenance.find("2 steps"), std::string::npos) << provenance;
  EXPECT_NE(provenance.find("plane: 3 samples"), std::string::npos) << provenance;
  EXPECT_NE(provenance.find("epochs=2"), std::string::npos) << provenance;
  EXPECT_EQ(ReadTrainState(dir / "a" / "checkpoints" / "step_00000002.ckpt").data,
            "plane: 3 samples (analytic)\n");

  TrainConfig b = SmallConfig(dir / "b");
  b.train.init_weights = first_ckpt.string();
  b.train.max_minutes = 1e-9;  // stops after its first step
  Trainer second(b);
  const auto sa = model::GetStateDict(*first.model()), sb = model::GetStateDict(*second.model());
  ASSERT_EQ(sa.size(), sb.size());
  for (size_t k = 0; k < sa.size(); ++k)
    EXPECT_TRUE(sa[k].second.equal(sb[k].second)) << sa[k].first;
  const TrainSummary s = second.Run(source);
  EXPECT_EQ(s.steps_taken, 1);
  EXPECT_FALSE(s.interrupted);
  EXPECT_NE(model::ReadCheckpointProvenance(dir / "b" / "model.ckpt").find(first_ckpt.string()),
            std::string::npos);
  // A fresh model differs from the loaded one (the load was not a no-op).
  Trainer fresh(SmallConfig(dir / "c"));
  const auto sc = model::GetStateDict(*fresh.model());
  bool differs = false;
  for (size_t k = 0; k < sa.size(); ++k) differs = differs || !sa[k].second.equal(sc[k].second);
  EXPECT_TRUE(differs);
  TrainConfig bad = SmallConfig(dir / "d");
  bad.train.init_weights = (dir / "missing.ckpt").string();
  EXPECT_THROW(Trainer{bad}, Error);
}

// Faults (docs/reliability.md "Faults"): the logs of a killed run, the output-folder lock, a
// full disk or an unwritable folder under a checkpoint, a full disk under the metrics.

// The rows of a metrics file without their wall times (which differ between runs): the JSON
// "seconds" field, the CSV's fifth column.
std::vector<std::string> Rows(const std::filesystem::path& path) {
  std::vector<std::string> rows;
  std::ifstream in(path);
  const std::regex json_seconds(R"("seconds":[^,]*,)"), csv_seconds(R"(^(([^,]*,){4})[^,]*,)");
  for (std::string l; std::getline(in, l);) {
    rows.push_back(std::regex_replace(l,
                                      path.extension() == ".csv" ? csv_seconds : json_seconds,
                                      path.extension() == ".csv" ? "$1" : ""));
  }
  return rows;
}

std::vector<std::string> Temporaries(const std::filesystem::path& dir) {
  std::vector<std::string> names;
  for (const auto& e : std::filesystem::directory_iterator(dir))
    if (IsTemporaryName(e.path().filename().string())) names.push_back(e.path().filename());
  return names;
}

// A run killed after step 5 and before its checkpoint (and after validating epoch 1) resumes
// from step 4: the rows past it, a torn last row and the killed run's temporary file are gone,
// and the logs equal an uninterrupted run's.
TEST(TrainerFaults, KilledRunsLogsAreTrimmedOnResume) {
  const auto dir = testing::CreateTestDir();
  PlaneSource source(3, 64), val(1, 64);
  TrainConfig full = SmallConfig(dir / "full");
  full.train.epochs = 3;
  full.train.max_steps = 7;
  Trainer(full).Run(source, &val);

  TrainConfig c = SmallConfig(dir / "killed");
  c.train.epochs = 3;
  c.train.checkpoint_every = 2;
  c.train.max_steps = 5;
  Trainer(c).Run(source, &val);
  const auto out = dir / "killed";
  std::filesystem::remove(out / "checkpoints" / "step_00000005.ckpt");
  std::ofstream(out / "metrics.jsonl", std::ios::app) << "{\"step\":6,\"epoch\":1,\"ba";
  std::ofstream(out / "validation.jsonl", std::ios::app) << "{\"epoch\":1,\"samples\":1}\n";
  std::ofstream(out / "checkpoints" / ".step_00000006.tmp-1-2-3.ckpt") << "torn";
  ASSERT_EQ(Rows(out / "metrics.jsonl").size(), 6u);

  c.train.max_steps = 7;
  Trainer resumed(c);
  resumed.Resume(out / "checkpoints");
  EXPECT_EQ(resumed.state().global_step, 4);
  EXPECT_TRUE(Temporaries(out / "checkpoints").empty());
  resumed.Run(source, &val);
  EXPECT_EQ(Rows(out / "metrics.jsonl"), Rows(dir / "full" / "metrics.jsonl"));
  EXPECT_EQ(Rows(out / "metrics.csv"), Rows(dir / "full" / "metrics.csv"));
  EXPECT_EQ(Rows(out / "metrics.csv").size(), 1u + 7u);
  EXPECT_EQ(Rows(out / "validation.jsonl"), Rows(dir / "full" / "validation.jsonl"));
  EXPECT_EQ(Rows(out / "validation.jsonl").size(), 2u);  // epochs 0 and 1 (steps 1-3, 4-6)
  EXPECT_EQ(Rows(out / "metrics.csv")[1].rfind("1,0,0,0.001,0,", 0), 0u);  // seconds dropped
}

// A second trainer into a folder that another one holds fails fast, naming the holder's pid.
TEST(TrainerFaults, SecondTrainerIntoTheSameFolderFails) {
  const auto dir = testing::CreateTestDir();
  PlaneSource source(1, 64);
  TrainConfig c = SmallConfig(dir);
  c.train.max_steps = 1;
  Trainer first(c);
  first.Run(source);
  Trainer second(c);
  try {
    second.Run(source);
    ADD_FAILURE() << "the second trainer ran";
  } catch (const IoError& e) {
    EXPECT_NE(std::string(e.what()).find("pid " + std::to_string(getpid())), std::string::npos)
        << e.what();
  }
  EXPECT_THROW(second.Resume(dir / "checkpoints"), IoError);
}

// ENOSPC under the step-3 checkpoint (the kernel's, through /dev/full): the run stops with an
// IoError naming the file and the cause, the step-2 checkpoint still resumes, nothing is left.
TEST(TrainerFaults, FullDiskUnderACheckpointKeepsThePreviousOne) {
  if (!std::filesystem::exists("/dev/full")) GTEST_SKIP() << "no /dev/full on this system";
  const auto dir = testing::CreateTestDir();
  PlaneSource source(4, 64);
  TrainConfig c = SmallConfig(dir);
  c.train.checkpoint_every = 1;
  std::string message = "(no IoError)";
  {
    Trainer t(c);
    t.on_step = [](const StepRecord& r) {
      if (r.step == 2) SetWriteFaultForTesting({"step_00000003"});
    };
    try {
      t.Run(source);
    } catch (const IoError& e) {
      message = e.what();
    }
    SetWriteFaultForTesting({});
  }
  EXPECT_NE(message.find("step_00000003.ckpt: cannot write"), std::string::npos) << message;
  EXPECT_NE(message.find(std::strerror(ENOSPC)), std::string::npos) << message;
  EXPECT_FALSE(std::filesystem::exists(dir / "checkpoints" / "step_00000003.ckpt"));
  EXPECT_TRUE(Temporaries(dir / "checkpoints").empty());
  Trainer resumed(c);
  resumed.Resume(dir / "checkpoints");
  EXPECT_EQ(resumed.state().global_step, 2);
}

// ENOSPC while appending step 3's metrics row: the run stops naming metrics.jsonl; the resume
// from the step-2 checkpoint drops the torn row and logs every step once.
TEST(TrainerFaults, FullDiskUnderTheMetricsIsTrimmedOnResume) {
  const auto dir = testing::CreateTestDir();
  PlaneSource source(4, 64);
  TrainConfig c = SmallConfig(dir);
  c.train.checkpoint_every = 2;
  c.train.max_steps = 4;
  {
    Trainer t(c);
    t.on_step = [](const StepRecord& r) {
      if (r.step == 2) SetWriteFaultForTesting({"metrics.jsonl", 20, ENOSPC});
    };
    try {
      t.Run(source);
      ADD_FAILURE() << "the full disk went unnoticed";
    } catch (const IoError& e) {
      EXPECT_NE(std::string(e.what()).find("metrics.jsonl: cannot append: " +
                                           std::string(std::strerror(ENOSPC))),
                std::string::npos)
          << e.what();
    }
    SetWriteFaultForTesting({});
  }
  EXPECT_EQ(Rows(dir / "metrics.jsonl").size(), 3u);  // steps 1, 2 and a torn 3
  Trainer resumed(c);
  resumed.Resume(dir / "checkpoints");
  resumed.Run(source);
  const auto rows = Rows(dir / "metrics.jsonl");
  ASSERT_EQ(rows.size(), 4u);
  for (size_t k = 0; k < rows.size(); ++k)
    EXPECT_EQ(rows[k].rfind("{\"step\":" + std::to_string(k + 1) + ",", 0), 0u) << rows[k];
}

// An unwritable checkpoints folder (root ignores permissions: skipped there).
TEST(TrainerFaults, UnwritableCheckpointFolderStopsWithTheCause) {
  if (geteuid() == 0) GTEST_SKIP() << "running as root, which ignores chmod 555";
  const auto dir = testing::CreateTestDir();
  PlaneSource source(4, 64);
  TrainConfig c = SmallConfig(dir);
  c.train.checkpoint_every = 1;
  Trainer t(c);
  t.on_step = [&](const StepRecord& r) {
    if (r.step == 2)
      std::filesystem::permissions(dir / "checkpoints", std::filesystem::perms(0555));
  };
  try {
    t.Run(source);
    ADD_FAILURE() << "wrote into a read-only folder";
  } catch (const IoError& e) {
    // The temporary file cannot be created in the read-only folder (checked as a non-root user).
    EXPECT_NE(std::string(e.what()).find("step_00000002.ckpt: cannot create the temporary file"),
              std::string::npos)
        << e.what();
    EXPECT_NE(std::string(e.what()).find(std::strerror(EACCES)), std::string::npos) << e.what();
  }
  std::filesystem::permissions(dir / "checkpoints", std::filesystem::perms(0755));
  EXPECT_EQ(ReadTrainState(dir / "checkpoints" / "step_00000001.ckpt").global_step, 1);
}

}  // namespace
}  // namespace m3vs::train
