#include "m3vs/data/loader.h"

#include <random>
#include <sstream>
#include <utility>

#include "m3vs/util/errors.h"

namespace m3vs::data {

void LoaderOptions::Check() const {
  CheckArg(batch_size >= 1, "LoaderOptions: batch_size must be >= 1");
  CheckArg(num_workers >= 0, "LoaderOptions: num_workers must be >= 0");
  CheckArg(prefetch >= 1, "LoaderOptions: prefetch must be >= 1");
}

std::string LoaderOptions::ToString() const {
  std::ostringstream ss;
  ss << "LoaderOptions{batch_size=" << batch_size << ", shuffle=" << shuffle << ", seed=" << seed
     << ", drop_last=" << drop_last << ", num_workers=" << num_workers << ", prefetch=" << prefetch
     << "}";
  return ss.str();
}

std::vector<int64_t> EpochOrder(int64_t n, bool shuffle, uint64_t seed, int epoch) {
  std::vector<int64_t> order(n);
  for (int64_t i = 0; i < n; ++i) order[i] = i;
  if (!shuffle) return order;
  std::mt19937_64 rng(seed + static_cast<uint64_t>(epoch) * 0x9E3779B97F4A7C15ull);
  for (int64_t i = n - 1; i > 0; --i) {
    const int64_t j = static_cast<int64_t>(rng() % static_cast<uint64_t>(i + 1));
    std::swap(order[i], order[j]);
  }
  return order;
}

MvsLoader::MvsLoader(std::shared_ptr<const MvsDataset> dataset, LoaderOptions options)
    : dataset_(std::move(dataset)), options_(options) {
  options_.Check();
  CheckArg(dataset_ != nullptr, "MvsLoader: null dataset");
}

MvsLoader::~MvsLoader() { StopWorkers(); }

int64_t MvsLoader::num_batches() const {
  const int64_t n = dataset_->size(), b = options_.batch_size;
  return options_.drop_last ? n / b : (n + b - 1) / b;
}

std::vector<int64_t> MvsLoader::BatchIndices(int64_t b) const {
  const int64_t begin = b * options_.batch_size;
  const int64_t end = std::min<int64_t>(begin + options_.batch_size, order_.size());
  return std::vector<int64_t>(order_.begin() + begin, order_.begin() + end);
}

MvsBatch MvsLoader::LoadBatch(int64_t b) const {
  std::vector<MvsSample> samples;
  for (int64_t index : BatchIndices(b)) samples.push_back(dataset_->Get(index));
  return Collate(samples);
}

void MvsLoader::StopWorkers() {
  {
    std::lock_guard<std::mutex> lock(mutex_);
    stop_ = true;
  }
  window_.notify_all();
  for (std::thread& t : workers_) t.join();
  workers_.clear();
}

void MvsLoader::StartEpoch(int epoch) {
  StopWorkers();
  order_ = EpochOrder(dataset_->size(), options_.shuffle, options_.seed, epoch);
  slots_.clear();
  next_to_take_ = 0;
  next_to_return_ = 0;
  stop_ = false;
  started_ = true;
  finished_ = false;
  for (int i = 0; i < options_.num_workers; ++i) workers_.emplace_back([this] { WorkerLoop(); });
}

void MvsLoader::WorkerLoop() {
  const int64_t total = num_batches();
  while (true) {
    int64_t b;
    {
      std::unique_lock<std::mutex> lock(mutex_);
      window_.wait(lock, [&] {
        return stop_ || next_to_take_ >= total ||
               next_to_take_ < next_to_return_ + options_.prefetch;
      });
      if (stop_ || next_to_take_ >= total) return;
      b = next_to_take_++;
    }
    Slot slot;
    try {
      slot.batch = LoadBatch(b);
    } catch (...) {
      slot.error = std::current_exception();
    }
    {
      std::lock_guard<std::mutex> lock(mutex_);
      slots_[b] = std::move(slot);
    }
    ready_.notify_all();
  }
}

std::optional<MvsBatch> MvsLoader::Next() {
  if (!started_) StartEpoch(0);
  if (finished_ || next_to_return_ >= num_batches()) {
    finished_ = true;
    return std::nullopt;
  }
  Slot slot;
  if (options_.num_workers == 0) {
    try {
      slot.batch = LoadBatch(next_to_return_);
    } catch (...) {
      slot.error = std::current_exception();
    }
    ++next_to_return_;
  } else {
    std::unique_lock<std::mutex> lock(mutex_);
    ready_.wait(lock, [&] { return slots_.count(next_to_return_) > 0; });
    slot = std::move(slots_[next_to_return_]);
    slots_.erase(next_to_return_);
    ++next_to_return_;
    lock.unlock();
    window_.notify_all();
  }
  if (slot.error) {
    finished_ = true;
    StopWorkers();
    std::rethrow_exception(slot.error);
  }
  return std::move(slot.batch);
}

}  // namespace m3vs::data
