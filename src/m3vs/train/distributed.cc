#include "m3vs/train/distributed.h"

#include <torch/csrc/distributed/c10d/PrefixStore.hpp>
#include <torch/csrc/distributed/c10d/ProcessGroupGloo.hpp>
#include <torch/csrc/distributed/c10d/TCPStore.hpp>
#ifdef M3VS_WITH_NCCL
#include <torch/csrc/distributed/c10d/ProcessGroupNCCL.hpp>
#endif

#include <cstdlib>
#include <exception>
#include <string>

#include "m3vs/util/errors.h"

namespace m3vs::train {
namespace {

int EnvInt(const char* name, int fallback) {
  const char* v = std::getenv(name);
  if (!v || !*v) return fallback;
  char* end = nullptr;
  const long x = std::strtol(v, &end, 10);
  if (*end != '\0' || x < 0 || x > 1 << 20) {
    throw InvalidArgument(std::string("environment variable ") + name + "='" + v +
                          "' is not a non-negative integer");
  }
  return static_cast<int>(x);
}

// Runs one collective; LibTorch's and Gloo's errors (a closed peer socket: a dead rank; a wait
// past `timeout`: a hung or dead rank) become an m3vs::Error naming the collective, the rank and
// the configured timeout (docs/reliability.md, "Distributed faults").
template <typename F>
void Collective(const char* what, int rank, std::chrono::seconds timeout, F&& f) {
  const auto fail = [&](const char* cause) {
    return Error(std::string("distributed ") + what + " failed on rank " + std::to_string(rank) +
                 " (timeout " + std::to_string(timeout.count()) +
                 " s; a peer rank may have died or hung): " + cause);
  };
  try {
    f();
  } catch (const c10::Error& e) {  // without LibTorch's backtrace
    throw fail(e.what_without_backtrace());
  } catch (const std::exception& e) {
    throw fail(e.what());
  }
}

}  // namespace

class ProcessGroupHandle {
 public:
  c10::intrusive_ptr<c10d::Store> store;
#ifdef M3VS_WITH_NCCL
  c10::intrusive_ptr<c10d::ProcessGroupNCCL> nccl;
#endif
  c10::intrusive_ptr<c10d::ProcessGroupGloo> gloo;

  c10::intrusive_ptr<c10d::Work> AllReduce(std::vector<at::Tensor>& t) {
#ifdef M3VS_WITH_NCCL
    if (nccl) return nccl->allreduce(t);
#endif
    return gloo->allreduce(t);
  }
  c10::intrusive_ptr<c10d::Work> Broadcast(std::vector<at::Tensor>& t) {
#ifdef M3VS_WITH_NCCL
    if (nccl) return nccl->broadcast(t);
#endif
    return gloo->broadcast(t);
  }
  c10::intrusive_ptr<c10d::Work> Barrier() {
#ifdef M3VS_WITH_NCCL
    if (nccl) return nccl->barrier();
#endif
    return gloo->barrier();
  }
};

void DistributedOptions::Check() const {
  CheckArg(timeout.count() > 0, "distributed timeout must be positive");
#ifndef M3VS_WITH_NCCL
  CheckArg(backend != DistributedBackend::kNccl,
           "this build has no NCCL: build against a CUDA LibTorch with -DM3VS_WITH_NCCL=ON");
#endif
}

std::optional<DistributedEnv> DistributedEnvFromEnvironment() {
  DistributedEnv env;
  env.world_size = EnvInt("WORLD_SIZE", 1);
  if (env.world_size <= 1) return std::nullopt;
  env.rank = EnvInt("RANK", 0);
  env.local_rank = EnvInt("LOCAL_RANK", env.rank);
  env.master_port = EnvInt("MASTER_PORT", 29500);
  if (const char* a = std::getenv("MASTER_ADDR"); a && *a) env.master_addr = a;
  if (const char* s = std::getenv("TORCHELASTIC_USE_AGENT_STORE")) {
    env.agent_store = std::string(s) == "True" || std::string(s) == "1";
  }
  env.restart_count = EnvInt("TORCHELASTIC_RESTART_COUNT", 0);
  CheckArg(env.rank < env.world_size, "RANK must be smaller than WORLD_SIZE");
  CheckArg(env.master_port > 0 && env.master_port < 65536, "MASTER_PORT out of range");
  return env;
}

Distributed::Distributed(const DistributedEnv& env, const DistributedOptions& options)
    : env_(env), options_(options), group_(std::make_unique<ProcessGroupHandle>()) {
  options_.Check();
  const auto timeout = std::chrono::duration_cast<std::chrono::milliseconds>(options_.timeout);
  try {
    c10d::TCPStoreOptions so;
    so.port = static_cast<std::uint16_t>(env_.master_port);
    so.isServer = env_.rank == 0 && !env_.agent_store;
    so.numWorkers = static_cast<std::size_t>(env_.world_size);
    so.waitWorkers = !env_.agent_store;
    so.timeout = timeout;
    group_->store = c10::make_intrusive<c10d::TCPStore>(env_.master_addr, so);
    if (env_.agent_store) {  // the agent's store outlives attempts: keys per attempt
      group_->store = c10::make_intrusive<c10d::PrefixStore>(
          "/worker/attempt_" + std::to_string(env_.restart_count), group_->store);
    }
#ifdef M3VS_WITH_NCCL
    if (options_.backend == DistributedBackend::kNccl) {
      auto o = c10d::ProcessGroupNCCL::Options::create();
      o->timeout = timeout;
      group_->nccl =
          c10::make_intrusive<c10d::ProcessGroupNCCL>(group_->store, env_.rank, env_.world_size, o);
      return;
    }
#endif
    auto o = c10d::ProcessGroupGloo::Options::create(timeout);
    o->devices.push_back(c10d::ProcessGroupGloo::createDefaultDevice());
    group_->gloo =
        c10::make_intrusive<c10d::ProcessGroupGloo>(group_->store, env_.rank, env_.world_size, o);
  } catch (const std::exception& e) {
    const auto* c10_error = dynamic_cast<const c10::Error*>(&e);
    throw Error("distributed rendezvous at " + env_.master_addr + ":" +
                std::to_string(env_.master_port) + " failed for rank " + std::to_string(env_.rank) +
                "/" + std::to_string(env_.world_size) + " (timeout " +
                std::to_string(options_.timeout.count()) +
                " s): " + (c10_error ? c10_error->what_without_backtrace() : e.what()));
  }
}

Distributed::~Distributed() = default;

void Distributed::AllReduceMean(std::vector<at::Tensor>& tensors) {
  if (tensors.empty()) return;
  Collective("all-reduce", env_.rank, options_.timeout, [&] {
    // One flat buffer: one collective per step instead of one per parameter.
    std::vector<at::Tensor> flat = {at::cat(
        [&] {
          std::vector<at::Tensor> parts;
          for (auto& t : tensors) parts.push_back(t.reshape(-1));
          return parts;
        }(),
        0)};
    group_->AllReduce(flat)->wait(options_.timeout);
    flat[0].div_(env_.world_size);
    int64_t offset = 0;
    for (auto& t : tensors) {
      const int64_t n = t.numel();
      t.copy_(flat[0].narrow(0, offset, n).view_as(t));
      offset += n;
    }
  });
}

void Distributed::Broadcast(std::vector<at::Tensor>& tensors) {
  Collective("broadcast", env_.rank, options_.timeout, [&] {
    for (auto& t : tensors) {
      std::vector<at::Tensor> one = {t};
      group_->Broadcast(one)->wait(options_.timeout);
    }
  });
}

void Distributed::Barrier() {
  Collective(
      "barrier", env_.rank, options_.timeout, [&] { group_->Barrier()->wait(options_.timeout); });
}

}  // namespace m3vs::train
