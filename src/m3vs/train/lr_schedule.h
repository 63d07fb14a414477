// The learning-rate schedule of the paper (section 4.1.1): 1e-3 for the first epoch, then halved
// every two epochs. The release implements it as MultiStepLR(milestones = {1, 3, 5, 7}, 0.5)
// stepped at the start of each epoch under PyTorch 1.0.1 semantics; we use the closed form
//   lr(e) = base_lr * gamma^(number of milestones <= e)
// which gives 1e-3, 5e-4, 5e-4, 2.5e-4, 2.5e-4, 1.25e-4, 1.25e-4, 6.25e-5, 6.25e-5, 6.25e-5 over
// the paper's 10 epochs (docs/training.md), independent of the LibTorch version.
#pragma once

#include <string>
#include <vector>

namespace m3vs::train {

struct LrScheduleOptions {
  double base_lr = 1e-3;                       // paper: 1e-3
  double gamma = 0.5;                          // paper: "decrease by 0.5"
  std::vector<int> milestones = {1, 3, 5, 7};  // epochs (0-based) at which lr is multiplied

  void Check() const;
  std::string ToString() const;
};

// Learning rate for 0-based `epoch`.
double LearningRateAt(const LrScheduleOptions& options, int epoch);

}  // namespace m3vs::train
