// Several datasets as one, each drawn with a sampling weight: training on real scans mixed with
// synthetic ones (data.scans_weight). An epoch has as many samples as the parts together; part k
// fills the share w_k / sum(w) of it, repeating its samples or spreading over them evenly.
#pragma once

#include <memory>
#include <string>
#include <vector>

#include "m3vs/data/dataset.h"

namespace m3vs::data {

class MixedDataset : public MvsDataset {
 public:
  struct Part {
    std::shared_ptr<const MvsDataset> dataset;
    double weight = 1.0;  // > 0
  };
  // InvalidArgument for no part, an empty part or a weight <= 0.
  explicit MixedDataset(std::vector<Part> parts);

  int64_t size() const override { return static_cast<int64_t>(index_.size()); }
  MvsSample Get(int64_t index) const override;
  std::string Describe(int64_t index) const override;

  // Samples of part k in one epoch.
  int64_t CountOf(size_t part) const { return counts_.at(part); }

 private:
  std::vector<Part> parts_;
  std::vector<int64_t> counts_;
  std::vector<std::pair<int, int64_t>> index_;  // (part, index in part)
};

}  // namespace m3vs::data
