#include "m3vs/data/mixed_dataset.h"

#include <cmath>

#include "m3vs/util/errors.h"

namespace m3vs::data {

MixedDataset::MixedDataset(std::vector<Part> parts) : parts_(std::move(parts)) {
  CheckArg(!parts_.empty(), "MixedDataset: no datasets");
  double total_weight = 0;
  int64_t total = 0;
  for (const Part& p : parts_) {
    CheckArg(p.dataset && p.dataset->size() > 0, "MixedDataset: an empty dataset");
    CheckArg(p.weight > 0 && std::isfinite(p.weight), "MixedDataset: weights must be > 0");
    total_weight += p.weight;
    total += p.dataset->size();
  }
  for (size_t k = 0; k < parts_.size(); ++k) {
    const int64_t n = parts_[k].dataset->size();
    const int64_t count =
        std::max<int64_t>(1, std::llround(total * parts_[k].weight / total_weight));
    counts_.push_back(count);
    // Sample j of the part's share: spread evenly over its samples, cycling when count > n.
    for (int64_t j = 0; j < count; ++j) {
      index_.emplace_back(static_cast<int>(k), count >= n ? j % n : j * n / count);
    }
  }
}

MvsSample MixedDataset::Get(int64_t index) const {
  CheckArg(index >= 0 && index < size(), "MixedDataset: index out of range");
  const auto& [part, i] = index_[index];
  return parts_[part].dataset->Get(i);
}

std::string MixedDataset::Describe(int64_t index) const {
  CheckArg(index >= 0 && index < size(), "MixedDataset: index out of range");
  const auto& [part, i] = index_[index];
  return parts_[part].dataset->Describe(i);
}

}  // namespace m3vs::data
