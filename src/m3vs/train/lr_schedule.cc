#include "m3vs/train/lr_schedule.h"

#include <cmath>
#include <sstream>

#include "m3vs/util/errors.h"

namespace m3vs::train {

void LrScheduleOptions::Check() const {
  CheckArg(base_lr > 0 && std::isfinite(base_lr), "train.lr must be positive");
  CheckArg(gamma > 0 && gamma <= 1, "train.lr_gamma must be in (0, 1]");
  for (size_t i = 0; i < milestones.size(); ++i) {
    CheckArg(milestones[i] >= 0, "train.lr_milestones must be non-negative");
    CheckArg(i == 0 || milestones[i] > milestones[i - 1], "train.lr_milestones must increase");
  }
}

std::string LrScheduleOptions::ToString() const {
  std::ostringstream os;
  os << "lr " << base_lr << ", gamma " << gamma << ", milestones [";
  for (size_t i = 0; i < milestones.size(); ++i) os << (i ? "," : "") << milestones[i];
  os << "]";
  return os.str();
}

double LearningRateAt(const LrScheduleOptions& options, int epoch) {
  int passed = 0;
  for (int m : options.milestones) passed += (m <= epoch) ? 1 : 0;
  return options.base_lr * std::pow(options.gamma, passed);
}

}  // namespace m3vs::train
