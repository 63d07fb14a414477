// Two Gloo processes on loopback: the test binary re-executes itself as the ranks.
#include "m3vs/train/distributed.h"

#include <ATen/ATen.h>
#include <arpa/inet.h>
#include <gtest/gtest.h>
#include <netinet/in.h>
#include <signal.h>
#include <sys/socket.h>
#include <sys/wait.h>
#include <torch/nn/modules/linear.h>
#include <torch/optim/adam.h>
#include <torch/serialize.h>
#include <unistd.h>

#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <fstream>
#include <regex>
#include <sstream>
#include <thread>
#include <utility>

#include "m3vs/train/train_config.h"
#include "m3vs/train/trainer.h"
#include "m3vs/util/errors.h"

#include "tests/testing.h"

namespace m3vs::train {
namespace {

constexpr int kSteps = 3;
constexpr int kGlobalBatch = 4;

int FreePort() {
  const int fd = socket(AF_INET, SOCK_STREAM, 0);
  sockaddr_in addr{};
  addr.sin_family = AF_INET;
  addr.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
  addr.sin_port = 0;
  bind(fd, reinterpret_cast<sockaddr*>(&addr), sizeof(addr));
  socklen_t len = sizeof(addr);
  getsockname(fd, reinterpret_cast<sockaddr*>(&addr), &len);
  const int port = ntohs(addr.sin_port);
  close(fd);
  return port;
}

// The data of step s: inputs (4, 8) and targets (4, 2), identical in every process.
std::pair<at::Tensor, at::Tensor> GlobalBatch(int step) {
  auto gen = at::make_generator<at::CPUGeneratorImpl>(100 + step);
  return {at::randn({kGlobalBatch, 8}, gen), at::randn({kGlobalBatch, 2}, gen)};
}

// Trains a linear model for kSteps on rows [lo, hi) of each global batch, averaging gradients
// through `dist` when given. Returns the flattened parameters.
at::Tensor Train(Distributed* dist, int lo, int hi) {
  torch::manual_seed(7);
  torch::nn::Linear model(8, 2);
  std::vector<at::Tensor> params = model->parameters();
  if (dist) dist->Broadcast(params);
  torch::optim::Adam opt(model->parameters(), torch::optim::AdamOptions(1e-2));
  for (int s = 0; s < kSteps; ++s) {
    auto [x, y] = GlobalBatch(s);
    opt.zero_grad();
    auto loss = (model->forward(x.slice(0, lo, hi)) - y.slice(0, lo, hi)).pow(2).mean();
    loss.backward();
    if (dist) {
      std::vector<at::Tensor> grads;
      for (auto& p : model->parameters()) grads.push_back(p.grad());
      dist->AllReduceMean(grads);
    }
    opt.step();
  }
  std::vector<at::Tensor> flat;
  for (auto& p : model->parameters()) flat.push_back(p.detach().reshape(-1));
  return at::cat(flat);
}

struct Child {
  pid_t pid = -1;
};

// Runs this binary as rank `rank` of `world`: the variables torchrun sets (RANK, WORLD_SIZE,
// LOCAL_RANK, MASTER_ADDR, MASTER_PORT) plus the worker's mode and output folder.
Child Spawn(int rank,
            int world,
            int port,
            const std::string& mode,
            const std::filesystem::path& out,
            const char* worker = "DistributedWorker.Run") {
  const std::string exe = std::filesystem::read_symlink("/proc/self/exe").string();
  Child c;
  c.pid = fork();
  if (c.pid == 0) {
    setenv("RANK", std::to_string(rank).c_str(), 1);
    setenv("WORLD_SIZE", std::to_string(world).c_str(), 1);
    setenv("LOCAL_RANK", std::to_string(rank).c_str(), 1);
    setenv("MASTER_ADDR", "127.0.0.1", 1);
    setenv("MASTER_PORT", std::to_string(port).c_str(), 1);
    setenv("M3VS_DDP_WORKER", mode.c_str(), 1);
    setenv("M3VS_DDP_OUT", out.c_str(), 1);
    const std::string filter = std::string("--gtest_filter=") + worker;
    execl(exe.c_str(), exe.c_str(), filter.c_str(), nullptr);
    _exit(127);
  }
  return c;
}

// Waits up to `seconds`; kills the child and returns -1 on timeout, else its exit status.
int WaitFor(const Child& c, double seconds) {
  const auto deadline = std::chrono::steady_clock::now() + std::chrono::duration<double>(seconds);
  int status = 0;
  while (std::chrono::steady_clock::now() < deadline) {
    if (waitpid(c.pid, &status, WNOHANG) == c.pid) {
      return WIFEXITED(status) ? WEXITSTATUS(status) : 128 + WTERMSIG(status);
    }
    std::this_thread::sleep_for(std::chrono::milliseconds(20));
  }
  kill(c.pid, SIGKILL);
  waitpid(c.pid, &status, 0);
  return -1;
}

// Exit status of a worker whose collective failed with an m3vs::Error (its message in rankR.err).
constexpr int kWorkerFailed = 4;
// The collective timeout of the hang test: short, so that the test stays fast.
constexpr int kHangTimeoutSeconds = 3;

void WriteText(const std::filesystem::path& path, const std::string& text) {
  std::ofstream(path) << text;
}

std::string ReadText(const std::filesystem::path& path) {
  std::ifstream in(path);
  std::ostringstream os;
  os << in.rdbuf();
  return os.str();
}

TEST(DistributedWorker, Run) {
  const char* mode = std::getenv("M3VS_DDP_WORKER");
  if (!mode) GTEST_SKIP() << "only runs as a child of the Distributed tests";
  auto env = DistributedEnvFromEnvironment();
  ASSERT_TRUE(env.has_value());
  const bool hang = std::string(mode) == "hang";
  DistributedOptions options;
  options.timeout = std::chrono::seconds(hang ? kHangTimeoutSeconds : 5);
  const std::filesystem::path out = std::getenv("M3VS_DDP_OUT");
  const std::string name = "rank" + std::to_string(env->rank);
  std::string error;
  double seconds = 0;
  {
    Distributed dist(*env, options);
    if (std::string(mode) == "die" && env->rank == 1) _exit(3);  // a rank that dies mid-training
    if (hang && env->rank == 1) raise(SIGSTOP);  // a rank that hangs: the test kills it
    const int per = kGlobalBatch / env->world_size;
    const auto start = std::chrono::steady_clock::now();
    if (!hang) {
      at::Tensor params = Train(&dist, env->rank * per, (env->rank + 1) * per);
      torch::save(params, (out / (name + ".pt")).string());
      return;
    }
    try {
      Train(&dist, env->rank * per, (env->rank + 1) * per);
    } catch (const Error& e) {
      error = e.what();
    }
    seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
  }  // the process group is destroyed (its threads joined) before the report: that must not hang
  WriteText(out / (name + ".err"), error);
  WriteText(out / (name + ".seconds"), std::to_string(seconds));
  _exit(error.empty() ? 0 : kWorkerFailed);
}

TEST(Distributed, TwoGlooRanksMatchOneProcessOnTheGlobalBatch) {
  if (std::getenv("M3VS_DDP_WORKER")) GTEST_SKIP();
  const auto dir = testing::CreateTestDir();
  const int port = FreePort();
  Child r0 = Spawn(0, 2, port, "train", dir), r1 = Spawn(1, 2, port, "train", dir);
  ASSERT_EQ(WaitFor(r0, 60), 0);
  ASSERT_EQ(WaitFor(r1, 60), 0);
  at::Tensor p0, p1;
  torch::load(p0, (dir / "rank0.pt").string());
  torch::load(p1, (dir / "rank1.pt").string());
  const at::Tensor single = Train(nullptr, 0, kGlobalBatch);
  EXPECT_ALLCLOSE(p0, p1, 0, 0);  // ranks stay bit-identical
  EXPECT_ALLCLOSE(p0, single, 1e-5, 1e-6);
  // And the averaged result differs from training on one shard alone.
  EXPECT_FALSE(at::allclose(Train(nullptr, 0, 2), single, 1e-5, 1e-6));
}

TEST(Distributed, DeadRankMakesTheOtherStopWithoutHanging) {
  if (std::getenv("M3VS_DDP_WORKER")) GTEST_SKIP();
  const auto dir = testing::CreateTestDir();
  const int port = FreePort();
  Child r0 = Spawn(0, 2, port, "die", dir), r1 = Spawn(1, 2, port, "die", dir);
  EXPECT_EQ(WaitFor(r1, 60), 3);
  const int status0 = WaitFor(r0, 60);  // bounded by the 5 s collective timeout
  EXPECT_NE(status0, 0);
  EXPECT_NE(status0, -1) << "rank 0 hung";
}

// --- A real Trainer on 2 ranks: a rank killed after a checkpoint, then --resume.

// Each rank's shard of a deterministic stream: 3 batches per epoch of random 64x64 3-view images
// seeded by (rank, epoch, batch), no ground truth (unsupervised).
using Batch = decltype(std::declval<BatchSource&>().Next())::value_type;
class ShardSource : public BatchSource {
 public:
  explicit ShardSource(int rank) : rank_(rank) {}
  int64_t BatchesPerEpoch() const override { return 3; }
  void StartEpoch(int64_t epoch, int64_t first) override { epoch_ = epoch, next_ = first; }
  std::optional<Batch> Next() override {
    if (next_ >= BatchesPerEpoch()) return std::nullopt;
    auto gen = at::make_generator<at::CPUGeneratorImpl>(
        static_cast<uint64_t>(rank_ * 10000 + epoch_ * 100 + next_++));
    const int64_t V = 3, S = 64, D = 8;
    Batch b;
    b.images = at::rand({1, V, 3, S, S}, gen);
    at::Tensor K = at::tensor({56.0f, 0.0f, 31.5f, 0.0f, 56.0f, 31.5f, 0.0f, 0.0f, 1.0f});
    b.intrinsics = K.view({1, 1, 3, 3}).expand({1, V, 3, 3}).contiguous();
    b.extrinsics = at::eye(4).repeat({1, V, 1, 1});
    for (int64_t v = 0; v < V; ++v) b.extrinsics[0][v][0][3] = -20.0 * v;
    b.depth_values = (at::arange(D, at::kFloat) * 20 + 530).unsqueeze(0);
    return b;
  }

 private:
  int rank_;
  int64_t epoch_ = 0, next_ = 0;
};

constexpr int64_t kTrainSteps = 4;  // 2 epochs of 3 batches, stopped after step 4
constexpr int64_t kKillAfter = 2;   // the killed run's rank 1 dies once step 2's checkpoint exists

TrainConfig WorkerConfig(const std::filesystem::path& out, int64_t max_steps) {
  TrainConfig c;
  ApplyTrainConfig({{"data.root", "unused"},
                    {"data.num_depth", "8"},
                    {"train.out_dir", out.string()},
                    {"train.epochs", "2"},
                    {"train.checkpoint_every", std::to_string(kKillAfter)},
                    {"train.max_steps", std::to_string(max_steps)},
                    {"train.threads", "1"}},
                   &c);
  return c;
}

// Modes: "full" (kTrainSteps steps), "killed" (rank 1 exits after step kKillAfter's checkpoint;
// rank 0 must stop with an m3vs::Error), "resume" (both continue from the last checkpoint).
// The ranks share M3VS_DDP_OUT as train.out_dir (only rank 0 writes there).
TEST(DistributedWorker, Train) {
  const char* mode_env = std::getenv("M3VS_DDP_WORKER");
  if (!mode_env) GTEST_SKIP() << "only runs as a child of the Distributed tests";
  const std::string mode = mode_env;
  auto env = DistributedEnvFromEnvironment();
  ASSERT_TRUE(env.has_value());
  const std::filesystem::path out = std::getenv("M3VS_DDP_OUT");
  DistributedOptions options;
  options.timeout = std::chrono::seconds(10);
  std::string error;
  {
    Distributed dist(*env, options);
    Trainer trainer(WorkerConfig(out, kTrainSteps), &dist);
    if (mode == "resume") trainer.Resume(out / "checkpoints");
    if (mode == "killed" && env->rank == 1) {
      trainer.on_step = [&](const StepRecord& r) {
        if (r.step != kKillAfter) return;
        // Rank 0 writes the checkpoint after this step (atomically: once it exists, it is whole).
        char name[32];
        std::snprintf(name, sizeof(name), "step_%08lld.ckpt", static_cast<long long>(r.step));
        const auto deadline = std::chrono::steady_clock::now() + std::chrono::seconds(60);
        while (!std::filesystem::exists(out / "checkpoints" / name) &&
               std::chrono::steady_clock::now() < deadline) {
          std::this_thread::sleep_for(std::chrono::milliseconds(20));
        }
        _exit(3);
      };
    }
    ShardSource source(env->rank);
    try {
      trainer.Run(source);
    } catch (const Error& e) {
      error = e.what();
    }
  }
  WriteText(out / ("rank" + std::to_string(env->rank) + ".err"), error);
  _exit(error.empty() ? 0 : kWorkerFailed);
}

// The rows of metrics.jsonl without their wall times.
std::vector<std::string> MetricRows(const std::filesystem::path& path) {
  std::vector<std::string> rows;
  std::ifstream in(path);
  const std::regex seconds(R"("seconds":[^,]*,)");
  for (std::string l; std::getline(in, l);) rows.push_back(std::regex_replace(l, seconds, ""));
  return rows;
}

// Two ranks train; in one run rank 1 is killed after step 2's checkpoint: rank 0 stops with an
// error (it does not hang), and both ranks restarted with Resume continue to the same metric rows
// as the uninterrupted 2-rank run. torchrun is emulated: its variables are set in the children.
TEST(Distributed, KilledRankThenResumeMatchesAnUninterruptedRun) {
  if (std::getenv("M3VS_DDP_WORKER")) GTEST_SKIP();
  const auto dir = testing::CreateTestDir();
  auto run =
      [&](const std::string& mode, const std::filesystem::path& out, int expect0, int expect1) {
        std::filesystem::create_directories(out);
        const int port = FreePort();
        Child r0 = Spawn(0, 2, port, mode, out, "DistributedWorker.Train"),
              r1 = Spawn(1, 2, port, mode, out, "DistributedWorker.Train");
        EXPECT_EQ(WaitFor(r1, 120), expect1) << mode << ": rank 1, " << ReadText(out / "rank1.err");
        EXPECT_EQ(WaitFor(r0, 120), expect0) << mode << ": rank 0, " << ReadText(out / "rank0.err");
      };
  run("full", dir / "full", 0, 0);
  const std::vector<std::string> full = MetricRows(dir / "full" / "metrics.jsonl");
  ASSERT_EQ(full.size(), static_cast<size_t>(kTrainSteps));

  run("killed", dir / "run", kWorkerFailed, 3);
  const std::string error = ReadText(dir / "run" / "rank0.err");
  EXPECT_NE(error.find("distributed all-reduce failed on rank 0"), std::string::npos) << error;
  std::printf("killed run, rank 0: %s\n", error.c_str());
  EXPECT_TRUE(std::filesystem::exists(dir / "run" / "checkpoints" / "step_00000002.ckpt"));
  EXPECT_EQ(MetricRows(dir / "run" / "metrics.jsonl").size(), static_cast<size_t>(kKillAfter));

  run("resume", dir / "run", 0, 0);
  EXPECT_EQ(MetricRows(dir / "run" / "metrics.jsonl"), full);
  EXPECT_NE(full.front(), full.back());  // it trained
}

// Rank 1 stops (SIGSTOP) after the rendezvous, before any collective: rank 0's collective fails
// with an m3vs::Error naming the timeout after about kHangTimeoutSeconds, not never.
TEST(Distributed, HungRankMakesTheOtherStopWithinTheTimeout) {
  if (std::getenv("M3VS_DDP_WORKER")) GTEST_SKIP();
  const auto dir = testing::CreateTestDir();
  const int port = FreePort();
  Child r0 = Spawn(0, 2, port, "hang", dir), r1 = Spawn(1, 2, port, "hang", dir);
  EXPECT_EQ(WaitFor(r0, 60), kWorkerFailed) << "rank 0 did not stop with an error";
  // Rank 1 is still there, stopped: it hung rather than died (WaitFor kills it).
  int status = 0;
  EXPECT_EQ(waitpid(r1.pid, &status, WNOHANG), 0);
  EXPECT_EQ(WaitFor(r1, 0), -1);
  const std::string error = ReadText(dir / "rank0.err");
  EXPECT_NE(error.find("distributed "), std::string::npos) << error;
  EXPECT_NE(error.find("failed on rank 0"), std::string::npos) << error;
  EXPECT_NE(error.find("timeout " + std::to_string(kHangTimeoutSeconds) + " s"), std::string::npos)
      << error;
  EXPECT_NE(error.find("hung"), std::string::npos) << error;
  EXPECT_EQ(error.find("frame #"), std::string::npos) << error;  // no LibTorch backtrace
  // A bound, not a benchmark: the collective gave up after its timeout, well before 5x it.
  const double seconds = std::stod(ReadText(dir / "rank0.seconds"));
  EXPECT_LT(seconds, 5.0 * kHangTimeoutSeconds);
}

TEST(Distributed, EnvironmentParsing) {
  if (std::getenv("M3VS_DDP_WORKER")) GTEST_SKIP();
  unsetenv("WORLD_SIZE");
  EXPECT_FALSE(DistributedEnvFromEnvironment().has_value());
  setenv("WORLD_SIZE", "two", 1);
  EXPECT_THROW(DistributedEnvFromEnvironment(), InvalidArgument);
  setenv("WORLD_SIZE", "2", 1);
  setenv("RANK", "2", 1);
  EXPECT_THROW(DistributedEnvFromEnvironment(), InvalidArgument);
  unsetenv("WORLD_SIZE");
  unsetenv("RANK");
}

}  // namespace
}  // namespace m3vs::train
