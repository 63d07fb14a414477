// Feeds a data::MvsDataset to the trainer: a deterministic shuffled order per (seed, epoch),
// drop-last batching (as the release), a per-rank shard of each global batch for data-parallel
// training, and the next batch loaded on worker threads while the current one trains.
// Not part of the LibTorch-only build (the data module needs OpenCV).
#pragma once

#include <future>
#include <memory>
#include <optional>
#include <vector>

#include "m3vs/data/dataset.h"
#include "m3vs/train/trainer.h"

namespace m3vs::train {

struct DatasetSourceOptions {
  int64_t batch_size = 4;  // global batch size (all ranks together)
  bool shuffle = true;
  uint64_t seed = 1;
  int64_t workers = 2;  // threads loading the samples of a batch
  int rank = 0;         // this process's shard of every global batch
  int world_size = 1;
  int64_t max_samples = 0;  // use only the first N samples of the dataset (0 = all)

  void Check() const;
};

class DatasetSource : public BatchSource {
 public:
  DatasetSource(std::shared_ptr<const data::MvsDataset> dataset, DatasetSourceOptions options);
  ~DatasetSource() override;

  int64_t BatchesPerEpoch() const override;
  void StartEpoch(int64_t epoch, int64_t first_batch) override;
  std::optional<geometry::ViewBatch> Next() override;

  // The dataset indices of global batch `batch` of `epoch` (all ranks).
  std::vector<int64_t> GlobalBatchIndices(int64_t epoch, int64_t batch) const;

 private:
  geometry::ViewBatch Load(int64_t epoch, int64_t batch) const;
  void Launch();

  std::shared_ptr<const data::MvsDataset> dataset_;
  const DatasetSourceOptions options_;
  int64_t epoch_ = 0, next_ = 0;
  std::future<geometry::ViewBatch> pending_;
};

}  // namespace m3vs::train
