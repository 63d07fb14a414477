// Data-parallel training over PyTorch's c10d: Gloo on CPU, NCCL when built against a CUDA LibTorch
// with M3VS_WITH_NCCL. Rendezvous goes through a TCPStore configured from the variables torchrun
// sets (RANK, WORLD_SIZE, LOCAL_RANK, MASTER_ADDR, MASTER_PORT), so
//   torchrun --nproc_per_node=K --no-python m3vs train ...
// works on one machine, and multi-node works the same way.
//
// Every collective has a timeout: if a rank dies or hangs, the others get an m3vs::Error naming
// the collective and the timeout within `timeout` (sooner when a dead peer's socket closes)
// instead of hanging; training then resumes from the last checkpoint (docs/reliability.md,
// "Distributed faults").
#pragma once

#include <ATen/core/Tensor.h>

#include <chrono>
#include <memory>
#include <optional>
#include <string>
#include <vector>

namespace m3vs::train {

enum class DistributedBackend { kGloo, kNccl };

struct DistributedOptions {
  DistributedBackend backend = DistributedBackend::kGloo;
  std::chrono::seconds timeout{120};  // per collective and for the rendezvous

  void Check() const;
};

struct DistributedEnv {
  int rank = 0;
  int world_size = 1;
  int local_rank = 0;
  std::string master_addr = "127.0.0.1";
  int master_port = 29500;
  // torchrun's static rendezvous (its default): its agent already serves the TCPStore at
  // MASTER_ADDR:MASTER_PORT (TORCHELASTIC_USE_AGENT_STORE=True), so every rank connects as a
  // client, under the prefix of the agent's restart attempt (TORCHELASTIC_RESTART_COUNT), as
  // PyTorch's env:// rendezvous does.
  bool agent_store = false;
  int restart_count = 0;
};

// Reads the torchrun variables (and TORCHELASTIC_USE_AGENT_STORE, TORCHELASTIC_RESTART_COUNT);
// nullopt when WORLD_SIZE is unset or 1. Throws InvalidArgument for malformed values.
std::optional<DistributedEnv> DistributedEnvFromEnvironment();

class ProcessGroupHandle;  // hides the c10d types from users of this header

class Distributed {
 public:
  // Connects every rank (blocking until all joined or `timeout`).
  Distributed(const DistributedEnv& env, const DistributedOptions& options);
  ~Distributed();
  Distributed(const Distributed&) = delete;
  Distributed& operator=(const Distributed&) = delete;

  int rank() const { return env_.rank; }
  int world_size() const { return env_.world_size; }
  bool is_main() const { return env_.rank == 0; }

  // In place: every tensor becomes the mean over ranks (gradient averaging).
  void AllReduceMean(std::vector<at::Tensor>& tensors);
  // In place: every rank gets rank 0's values (initial parameters).
  void Broadcast(std::vector<at::Tensor>& tensors);
  void Barrier();

 private:
  DistributedEnv env_;
  DistributedOptions options_;
  std::unique_ptr<ProcessGroupHandle> group_;
};

}  // namespace m3vs::train
