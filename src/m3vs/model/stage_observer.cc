#include "m3vs/model/stage_observer.h"

namespace m3vs::model {

std::string ToString(Stage stage) {
  switch (stage) {
    case Stage::kFeatures:
      return "features";
    case Stage::kCostVolume:
      return "cost_volume";
    case Stage::kRegularization:
      return "regularization";
    case Stage::kHead:
      return "head";
    case Stage::kNormalDepth:
      return "normal_depth";
  }
  return "unknown";
}

}  // namespace m3vs::model
