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
#include <cstdlib>
#include <thread>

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

Child Spawn(
    int rank, int world, int port, const std::string& mode, const std::filesystem::path& out) {
  const std::string exe = std::filesystem::read_symlink("/proc/self/exe").string();
  Child c;
  c.pid = fork();
  if (c.pid == 0) {
    setenv("RANK", std::to_string(rank).c_str(), 1);
    setenv("WORLD_SIZE", std::to_string(world).c_str(), 1);
    setenv("MASTER_ADDR", "127.0.0.1", 1);
    setenv("MASTER_PORT", std::to_string(port).c_str(), 1);
    setenv("M3VS_DDP_WORKER", mode.c_str(), 1);
    setenv("M3VS_DDP_OUT", out.c_str(), 1);
    execl(exe.c_str(), exe.c_str(), "--gtest_filter=DistributedWorker.Run", nullptr);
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

TEST(DistributedWorker, Run) {
  const char* mode = std::getenv("M3VS_DDP_WORKER");
  if (!mode) GTEST_SKIP() << "only runs as a child of the Distributed tests";
  auto env = DistributedEnvFromEnvironment();
  ASSERT_TRUE(env.has_value());
  DistributedOptions options;
  options.timeout = std::chrono::seconds(5);
  Distributed dist(*env, options);
  const std::filesystem::path out = std::getenv("M3VS_DDP_OUT");
  if (std::string(mode) == "die" && env->rank == 1) _exit(3);  // a rank that dies mid-training
  const int per = kGlobalBatch / env->world_size;
  at::Tensor params = Train(&dist, env->rank * per, (env->rank + 1) * per);
  torch::save(params, (out / ("rank" + std::to_string(env->rank) + ".pt")).string());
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
