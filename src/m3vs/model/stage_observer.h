// Stage boundaries of M3vsNet::forward, reported to an observer: how `m3vs bench`
// (train/profile.h) times the real forward stage by stage instead of re-composing it.
#pragma once

#include <string>

namespace m3vs::model {

enum class Stage {
  kFeatures,        // the feature net on every view (ViewFeatures)
  kCostVolume,      // one variance-volume build: the whole volume, a depth slab or a tile;
                    // reported INSIDE kRegularization, once per build
  kRegularization,  // the 3-D U-Net to logits (B, D, H/4, W/4), cost-volume builds included
  kHead,            // softmax, soft-argmin depth, photometric confidence
  kNormalDepth,     // normals and the normal-refined depth (normal_depth only)
};
std::string ToString(Stage stage);  // "features", "cost_volume", "regularization", "head", ...

// Receives OnStageBegin(s) ... OnStageEnd(s) around each stage, on the thread that calls
// forward(). Stages nest only as documented above (kCostVolume within kRegularization); an
// exception inside a stage still ends it. The observer must not throw.
class StageObserver {
 public:
  virtual ~StageObserver() = default;
  virtual void OnStageBegin(Stage stage) = 0;
  virtual void OnStageEnd(Stage stage) = 0;
};

// Begin on construction, End on destruction (also when the stage throws); no-op for nullptr.
class StageScope {
 public:
  StageScope(StageObserver* observer, Stage stage) : observer_(observer), stage_(stage) {
    if (observer_) observer_->OnStageBegin(stage_);
  }
  ~StageScope() {
    if (observer_) observer_->OnStageEnd(stage_);
  }
  StageScope(const StageScope&) = delete;
  StageScope& operator=(const StageScope&) = delete;

 private:
  StageObserver* observer_;
  Stage stage_;
};

}  // namespace m3vs::model
