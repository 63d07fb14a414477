// A batch loader over an MvsDataset: worker threads prepare batches ahead of the consumer into a
// bounded window (at most `prefetch` batches in memory beyond the one being consumed); batches
// come out in a fixed order whatever the thread timing, so a run is reproducible given the seed.
//
//   LoaderOptions options;
//   options.batch_size = 4;
//   options.shuffle = true;
//   MvsLoader loader(dataset, options);
//   for (int epoch = 0; epoch < n; ++epoch) {
//     loader.StartEpoch(epoch);
//     while (std::optional<MvsBatch> batch = loader.Next()) { ... }
//   }
//
// A worker's exception (IoError naming the file, DataError, ...) is rethrown by Next() at the
// batch it belongs to; the epoch then ends (the next Next() returns nullopt).
#pragma once

#include <condition_variable>
#include <cstdint>
#include <exception>
#include <map>
#include <memory>
#include <mutex>
#include <optional>
#include <string>
#include <thread>
#include <vector>

#include "m3vs/data/dataset.h"
#include "m3vs/data/sample.h"

namespace m3vs::data {

struct LoaderOptions {
  int batch_size = 1;      // samples per batch
  bool shuffle = false;    // permute the samples each epoch (seeded by seed and epoch)
  uint64_t seed = 0;       // shuffle seed
  bool drop_last = false;  // drop a final batch smaller than batch_size
  int num_workers = 2;     // worker threads; 0 = load on the calling thread inside Next()
  int prefetch = 4;        // batches prepared ahead of the consumer (>= 1)

  void Check() const;
  std::string ToString() const;
};

// The sample order of one epoch: 0..n-1, or a Fisher-Yates permutation driven by
// std::mt19937_64(seed + epoch * 0x9E3779B97F4A7C15) (portable: no std::shuffle, whose results
// differ between standard libraries).
std::vector<int64_t> EpochOrder(int64_t n, bool shuffle, uint64_t seed, int epoch);

class MvsLoader {
 public:
  MvsLoader(std::shared_ptr<const MvsDataset> dataset, LoaderOptions options);
  ~MvsLoader();
  MvsLoader(const MvsLoader&) = delete;
  MvsLoader& operator=(const MvsLoader&) = delete;

  // Stops the current epoch (if any) and starts `epoch`. Next() starts epoch 0 if never called.
  void StartEpoch(int epoch);
  // The next batch of the epoch, nullopt at its end. Rethrows a worker's exception.
  std::optional<MvsBatch> Next();

  int64_t num_batches() const;
  // The dataset indices of batch `b` in the current epoch.
  std::vector<int64_t> BatchIndices(int64_t b) const;
  const std::vector<int64_t>& order() const { return order_; }
  const MvsDataset& dataset() const { return *dataset_; }

 private:
  struct Slot {
    std::optional<MvsBatch> batch;
    std::exception_ptr error;
  };
  MvsBatch LoadBatch(int64_t b) const;
  void WorkerLoop();
  void StopWorkers();

  const std::shared_ptr<const MvsDataset> dataset_;
  const LoaderOptions options_;
  std::vector<int64_t> order_;
  bool started_ = false;
  bool finished_ = false;

  // Shared with the workers, guarded by mutex_.
  std::mutex mutex_;
  std::condition_variable ready_;   // a slot was filled
  std::condition_variable window_;  // the consumer advanced or stop was requested
  std::map<int64_t, Slot> slots_;
  int64_t next_to_take_ = 0;    // next batch a worker will prepare
  int64_t next_to_return_ = 0;  // next batch Next() returns
  bool stop_ = false;
  std::vector<std::thread> workers_;
};

}  // namespace m3vs::data
