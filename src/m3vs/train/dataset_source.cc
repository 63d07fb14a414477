#include "m3vs/train/dataset_source.h"

#include <algorithm>
#include <numeric>
#include <random>

#include "m3vs/util/errors.h"
#include "m3vs/util/system.h"

namespace m3vs::train {

void DatasetSourceOptions::Check() const {
  CheckArg(batch_size > 0, "batch size must be positive");
  CheckArg(world_size >= 1 && rank >= 0 && rank < world_size, "bad rank/world size");
  CheckArg(batch_size % world_size == 0,
           "the global batch size (" + std::to_string(batch_size) +
               ") must be divisible by the number of ranks (" + std::to_string(world_size) + ")");
  CheckArg(workers >= 0 && max_samples >= 0, "workers and max_samples must be >= 0");
}

DatasetSource::DatasetSource(std::shared_ptr<const data::MvsDataset> dataset,
                             DatasetSourceOptions options)
    : dataset_(std::move(dataset)), options_(options) {
  options_.Check();
  if (!dataset_ || dataset_->size() == 0) throw DataError("the dataset is empty");
  if (BatchesPerEpoch() == 0) {
    throw DataError("the dataset has " + std::to_string(dataset_->size()) +
                    " samples, fewer than one batch of " + std::to_string(options_.batch_size));
  }
}

DatasetSource::~DatasetSource() {
  if (pending_.valid()) pending_.wait();
}

int64_t DatasetSource::BatchesPerEpoch() const {
  int64_t n = dataset_->size();
  if (options_.max_samples > 0) n = std::min(n, options_.max_samples);
  return n / options_.batch_size;  // drop_last, as the release's DataLoader
}

std::vector<int64_t> DatasetSource::GlobalBatchIndices(int64_t epoch, int64_t batch) const {
  int64_t n = dataset_->size();
  if (options_.max_samples > 0) n = std::min(n, options_.max_samples);
  std::vector<int64_t> order(n);
  std::iota(order.begin(), order.end(), 0);
  if (options_.shuffle) {
    std::mt19937_64 rng(options_.seed * 1000003ULL + static_cast<uint64_t>(epoch));
    std::shuffle(order.begin(), order.end(), rng);
  }
  const int64_t b = options_.batch_size;
  return std::vector<int64_t>(order.begin() + batch * b, order.begin() + (batch + 1) * b);
}

geometry::ViewBatch DatasetSource::Load(int64_t epoch, int64_t batch) const {
  const std::vector<int64_t> global = GlobalBatchIndices(epoch, batch);
  const int64_t per = options_.batch_size / options_.world_size;
  std::vector<int64_t> mine(global.begin() + options_.rank * per,
                            global.begin() + (options_.rank + 1) * per);
  std::vector<data::MvsSample> samples(mine.size());
  ParallelFor(
      0,
      static_cast<int64_t>(mine.size()),
      [&](int64_t i) { samples[i] = dataset_->Get(mine[i]); },
      static_cast<int>(std::max<int64_t>(1, options_.workers)));
  return data::Collate(samples).views;
}

void DatasetSource::Launch() {
  if (next_ >= BatchesPerEpoch()) return;
  const int64_t epoch = epoch_, batch = next_;
  pending_ = std::async(std::launch::async, [this, epoch, batch] { return Load(epoch, batch); });
}

void DatasetSource::StartEpoch(int64_t epoch, int64_t first_batch) {
  if (pending_.valid()) pending_.wait();
  pending_ = {};
  epoch_ = epoch;
  next_ = first_batch;
  Launch();
}

std::optional<geometry::ViewBatch> DatasetSource::Next() {
  if (!pending_.valid()) return std::nullopt;
  geometry::ViewBatch b = pending_.get();  // rethrows a loading error with its message
  ++next_;
  Launch();
  return b;
}

}  // namespace m3vs::train
