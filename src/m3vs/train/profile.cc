#include "m3vs/train/profile.h"

#include <ATen/ATen.h>
#include <ATen/Parallel.h>
#include <c10/core/InferenceMode.h>
#include <torch/cuda.h>
#include <torch/optim/adam.h>
#include <torch/version.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <functional>
#include <map>
#include <memory>
#include <optional>
#include <sstream>
#include <string>

#include "m3vs/loss/multi_metric_loss.h"
#include "m3vs/loss/vgg16.h"
#include "m3vs/model/stage_observer.h"
#include "m3vs/train/json_text.h"
#include "m3vs/train/train_options.h"
#include "m3vs/train/train_step.h"
#include "m3vs/util/errors.h"
#include "m3vs/util/system.h"

namespace m3vs::train {
namespace {

// Rough element-wise FLOP per element of the memory-bound stages (gflop_estimated = true);
// they only make the stages' GFLOP/s comparable between runs, not with the conv layers.
constexpr double kWarpFlopPerChannel = 10;  // bilinear tap weights + sum and sum of squares
constexpr double kHomographyFlop = 15;      // per (source, depth, pixel)
constexpr double kHeadFlop = 13;            // softmax 4, soft-argmin 2, confidence 7 per voxel
constexpr double kNormalDepthFlop = 400;    // 8 cross products + 8 plane predictions per pixel
constexpr double kPhotoFlop = 80, kSsimFlop = 900, kSmoothFlop = 60;  // per (source,) pixel
constexpr double kAdamFlop = 13;                                      // per parameter
constexpr double kBackwardFactor = 2;  // grad input + grad weight ~ 2 x the forward

// A fronto-parallel rig at DTU scale: identical K (f = 1.2 W), source i shifted 60 mm * ceil(i/2)
// alternately along +x and +y, hypotheses over [425, 905] mm, so every warp lands mostly inside.
geometry::ViewBatch MakeInputs(const ProfileOptions& o, const c10::Device& device) {
  const int64_t b = o.batch, v = o.num_views, d = o.num_depth;
  const float w = static_cast<float>(o.width), h = static_cast<float>(o.height);
  geometry::ViewBatch in;
  in.images = at::rand({b, v, 3, o.height, o.width});
  auto k = at::tensor({1.2f * w, 0.0f, w / 2, 0.0f, 1.2f * w, h / 2, 0.0f, 0.0f, 1.0f});
  in.intrinsics = k.view({1, 1, 3, 3}).expand({b, v, 3, 3}).contiguous();
  in.extrinsics = at::eye(4).view({1, 1, 4, 4}).repeat({b, v, 1, 1});
  for (int64_t i = 1; i < v; ++i) {
    in.extrinsics.select(1, i)
        .select(1, i % 2 == 1 ? 0 : 1)
        .select(1, 3)
        .fill_(-60.0f * ((i + 1) / 2));
  }
  in.depth_values = at::linspace(425.0, 905.0, d).view({1, d}).expand({b, d}).contiguous();
  return in.To(device);
}

// Accumulates the wall time of named stages over the measured iterations.
class StageClock {
 public:
  explicit StageClock(const c10::Device& device)
      : cuda_(device.is_cuda()), index_(device.index()) {}
  void set_measuring(bool on) { measuring_ = on; }
  void Run(const std::string& name, const std::function<void()>& body) {
    Sync();
    Timer timer;
    body();
    Sync();
    if (!measuring_) return;
    seconds_[name] += timer.Seconds();
  }
  void Add(const std::string& name, double seconds) {
    if (measuring_) seconds_[name] += seconds;
  }
  double Seconds(const std::string& name) const {
    auto it = seconds_.find(name);
    return it == seconds_.end() ? 0 : it->second;
  }
  void Sync() const {
    if (cuda_) torch::cuda::synchronize(index_ < 0 ? -1 : index_);
  }

 private:
  bool cuda_;
  int64_t index_;
  bool measuring_ = false;
  std::map<std::string, double> seconds_;
};

// Times the stages M3vsNet::forward reports (model/stage_observer.h). A stage's time excludes the
// stages nested in it: the cost-volume builds inside the regularisation (slab by slab in
// inference) count as cost_volume only.
class ForwardStageTimer : public model::StageObserver {
 public:
  explicit ForwardStageTimer(StageClock* clock) : clock_(clock) {}
  void OnStageBegin(model::Stage) override {
    clock_->Sync();
    open_.push_back({Timer(), 0.0});
  }
  void OnStageEnd(model::Stage stage) override {
    clock_->Sync();
    const double total = open_.back().timer.Seconds();
    clock_->Add(model::ToString(stage), total - open_.back().nested);
    open_.pop_back();
    if (!open_.empty()) open_.back().nested += total;
  }

 private:
  struct Open {
    Timer timer;
    double nested;  // seconds of the stages finished inside this one
  };
  StageClock* clock_;
  std::vector<Open> open_;
};

// Installs an observer on the model for one scope.
class ObserverScope {
 public:
  ObserverScope(model::M3vsNet& net, model::StageObserver* observer) : net_(net) {
    net_->SetStageObserver(observer);
  }
  ~ObserverScope() { net_->SetStageObserver(nullptr); }
  ObserverScope(const ObserverScope&) = delete;
  ObserverScope& operator=(const ObserverScope&) = delete;

 private:
  model::M3vsNet& net_;
};

// The paper's loss with only the terms chosen by `keep` switched on.
loss::LossOptions OnlyTerm(const std::string& keep) {
  loss::LossOptions o;
  o.photo.enabled = keep == "photo";
  o.ssim.enabled = keep == "ssim";
  o.smooth.enabled = keep == "smooth";
  o.feature.enabled = keep == "feature";
  return o;
}

}  // namespace

std::string ToString(ProfileMode mode) {
  return mode == ProfileMode::kInference ? "inference" : "train";
}

void ProfileOptions::Check() const {
  CheckArg(width > 0 && height > 0 && width % 32 == 0 && height % 32 == 0,
           "profile: width and height must be positive multiples of 32, got " +
               std::to_string(width) + "x" + std::to_string(height));
  CheckArg(num_depth > 0 && num_depth % 8 == 0,
           "profile: num_depth must be a positive multiple of 8, got " + std::to_string(num_depth));
  CheckArg(num_views >= 2, "profile: num_views must be >= 2 (reference + sources)");
  CheckArg(batch >= 1, "profile: batch must be >= 1");
  CheckArg(warmup >= 0, "profile: warmup must be >= 0");
  CheckArg(depth_chunk >= 0, "profile: depth_chunk must be >= 0");
  CheckArg(iterations >= 1, "profile: iterations must be >= 1");
  CheckArg(device == "cpu" || device.rfind("cuda", 0) == 0,
           "profile: device must be cpu or cuda[:N]");
}

std::string ProfileOptions::ToString() const {
  std::ostringstream os;
  os << "mode=" << train::ToString(mode) << " width=" << width << " height=" << height
     << " num_depth=" << num_depth << " num_views=" << num_views << " batch=" << batch
     << " precision=" << model::ToString(precision) << " depth_chunk=" << depth_chunk
     << " staged=" << staged << " warmup=" << warmup << " iterations=" << iterations
     << " seed=" << seed << " device=" << device;
  return os.str();
}

const StageTime* ProfileResult::Find(const std::string& name) const {
  for (const auto& s : stages) {
    if (s.name == name) return &s;
  }
  return nullptr;
}

ProfileResult RunProfile(const ProfileOptions& o) {
  o.Check();
  const c10::Device device(o.device);
  const bool train = o.mode == ProfileMode::kTrainStep;
  torch::manual_seed(o.seed);
  model::M3vsNetOptions model_options;
  model_options.precision = model::ResolvePrecision(o.precision, device.type());
  model_options.depth_chunk = o.depth_chunk;
  model::M3vsNet net(model_options);
  net->to(device);
  const geometry::ViewBatch in = MakeInputs(o, device);
  const int64_t b = o.batch, v = o.num_views, d = o.num_depth;
  const int64_t h4 = o.height / 4, w4 = o.width / 4;

  // Training: the trainer's Adam, a seeded random VGG16 (speed does not depend on its weights)
  // and the paper's loss, once whole and once split into its terms.
  const TrainOptions defaults;
  std::unique_ptr<torch::optim::Adam> adam;
  loss::Vgg16 vgg{nullptr};
  const loss::LossOptions loss_options;
  const std::vector<int> vgg_layers = loss_options.RequiredVggLayers();
  const std::vector<std::string> terms = {"photo", "ssim", "smooth", "feature"};
  std::vector<loss::MultiMetricLoss> term_losses;
  if (train) {
    adam =
        std::make_unique<torch::optim::Adam>(net->parameters(),
                                             torch::optim::AdamOptions(defaults.lr.base_lr)
                                                 .betas({defaults.adam_beta1, defaults.adam_beta2})
                                                 .eps(defaults.adam_eps)
                                                 .weight_decay(defaults.weight_decay));
    vgg = loss::Vgg16(o.seed);
    loss::FreezeVgg16(vgg, device, model::UNetDtype(model_options.precision));  // as the trainer
    for (const auto& t : terms) term_losses.emplace_back(OnlyTerm(t));
    net->train();
  } else {
    net->eval();
  }
  const loss::MultiMetricLoss full_loss(loss_options);

  StageClock clock(device);
  ForwardStageTimer forward_stages(&clock);
  // Training: the trainer's own step (train/train_step.h) with the paper's loss.
  TrainStepModules step;
  step.model = net;
  step.vgg = vgg;
  step.vgg_layers = vgg_layers;
  step.loss = [&](const loss::LossInputs& li) { return full_loss.Compute(li); };
  step.optimizer = adam.get();
  step.train = &defaults;
  // The same step with the loss computed term by term, each term timed (they sum to the total).
  TrainStepModules by_term = step;
  by_term.loss = [&](const loss::LossInputs& li) {
    loss::LossResult r;
    for (size_t t = 0; t < terms.size(); ++t) {
      clock.Run("loss_" + terms[t], [&] {
        const auto part = term_losses[t].Compute(li).total;
        r.total = r.total.defined() ? r.total + part : part;
      });
    }
    return r;
  };
  const auto timed_phase = [&](const char* phase, const std::function<void()>& body) {
    clock.Run(std::string(phase) == "zero_grad" ? "optimizer" : phase, body);
  };
  // One pass with every stage timed: the real forward reporting its stages (features,
  // cost_volume, regularization, head, normal_depth), in training within the step's own phases.
  auto staged_pass = [&] {
    ObserverScope observe(net, &forward_stages);
    if (!train) {
      c10::InferenceMode inference;
      net->forward(in);
      return;
    }
    if (!RunTrainStep(by_term, in, timed_phase).finite) {
      throw Error("profile: non-finite training loss");
    }
  };
  // The real call: model->forward, or one training step as Trainer::Step takes it.
  auto full_pass = [&] {
    if (!train) {
      c10::InferenceMode inference;
      net->forward(in);
      return;
    }
    if (!RunTrainStep(step, in).finite) throw Error("profile: non-finite training loss");
  };

  for (int64_t i = 0; i < o.warmup; ++i) {
    if (o.staged) staged_pass();
    full_pass();
  }
  // Interleaved, so that load from other processes on a shared machine hits both alike. The peak
  // is reset before each pass (a pass frees its intermediates before the next one starts).
  clock.set_measuring(true);
  ProfileResult result;
  for (int64_t i = 0; i < o.iterations; ++i) {
    if (o.staged) {
      ResetPeakRss();
      staged_pass();
      result.staged_peak_rss_bytes = std::max(result.staged_peak_rss_bytes, PeakRssBytes());
    }
    ResetPeakRss();
    clock.Run("full", full_pass);
    result.peak_rss_bytes = std::max(result.peak_rss_bytes, PeakRssBytes());
  }

  // Work per iteration of each stage (see the constants above).
  const double voxels = static_cast<double>(b) * d * h4 * w4,
               pixels = static_cast<double>(b) * h4 * w4;
  std::map<std::string, std::pair<double, bool>> gflop = {
      {"features", {b * v * FeatureNetGflop(model_options.feature_net, o.width, o.height), false}},
      {"cost_volume",
       {voxels * ((v - 1) * (kHomographyFlop + kWarpFlopPerChannel * 32) + 7 * 32) / 1e9, true}},
      {"regularization", {b * CostRegNetGflop(d, h4, w4), false}},
      {"head", {kHeadFlop * voxels / 1e9, true}},
      {"normal_depth", {kNormalDepthFlop * pixels / 1e9, true}},
  };
  if (train) {
    gflop["vgg_features"] = {b * v * Vgg16Gflop(o.width, o.height, vgg_layers.back()), false};
    gflop["loss_photo"] = {kPhotoFlop * pixels * (v - 1) / 1e9, true};
    gflop["loss_ssim"] = {kSsimFlop * pixels * (v - 1) / 1e9, true};
    gflop["loss_smooth"] = {kSmoothFlop * pixels / 1e9, true};
    double feature = 0;
    for (const int layer : vgg_layers) {
      const int s = loss::VggLayerStride(layer);
      const double channels = layer == 8 ? 128 : layer == 15 ? 256 : 512;
      feature +=
          b * (v - 1.0) * (o.height / s) * (o.width / s) * (20 + kWarpFlopPerChannel * channels);
    }
    gflop["loss_feature"] = {feature / 1e9, true};
    double differentiable = 0;
    for (const auto& [name, g] : gflop) {
      if (name != "vgg_features") differentiable += g.first;
    }
    gflop["backward"] = {kBackwardFactor * differentiable, true};
    gflop["optimizer"] = {kAdamFlop * model::CountParameters(*net) / 1e9, true};
  }

  result.options = o;
  result.threads = at::get_num_threads();
  result.torch_version = TORCH_VERSION;
  result.parameters = model::CountParameters(*net);
  const double n = static_cast<double>(o.iterations);
  std::vector<std::string> order = {
      "features", "cost_volume", "regularization", "head", "normal_depth"};
  if (train) {
    for (const char* name : {"vgg_features",
                             "loss_photo",
                             "loss_ssim",
                             "loss_smooth",
                             "loss_feature",
                             "backward",
                             "optimizer"}) {
      order.push_back(name);
    }
  }
  for (const auto& name : order) {
    StageTime s;
    s.name = name;
    s.seconds = clock.Seconds(name) / n;
    std::tie(s.gflop, s.gflop_estimated) = gflop.at(name);
    result.full_gflop += s.gflop;
    if (!o.staged) continue;  // only the real call was timed
    result.stage_sum_seconds += s.seconds;
    result.stages.push_back(s);
  }
  result.full_seconds = clock.Seconds("full") / n;
  return result;
}

std::string ToJson(const ProfileResult& r) {
  const auto& o = r.options;
  std::ostringstream js;
  js << "{\"config\":{\"mode\":" << JsonString(ToString(o.mode)) << ",\"width\":" << o.width
     << ",\"height\":" << o.height << ",\"num_depth\":" << o.num_depth
     << ",\"views\":" << o.num_views << ",\"batch\":" << o.batch
     << ",\"precision\":" << JsonString(model::ToString(o.precision)) << ",\"warmup\":" << o.warmup
     << ",\"iterations\":" << o.iterations << ",\"seed\":" << o.seed
     << ",\"device\":" << JsonString(o.device) << "},\"threads\":" << r.threads
     << ",\"torch_version\":" << JsonString(r.torch_version) << ",\"parameters\":" << r.parameters
     << ",\"stages\":[";
  for (size_t i = 0; i < r.stages.size(); ++i) {
    const auto& s = r.stages[i];
    js << (i ? "," : "") << "{\"name\":" << JsonString(s.name)
       << ",\"seconds\":" << JsonNumber(s.seconds) << ",\"gflop\":" << JsonNumber(s.gflop)
       << ",\"gflop_per_s\":" << JsonNumber(s.GflopPerSecond())
       << ",\"gflop_estimated\":" << (s.gflop_estimated ? "true" : "false") << "}";
  }
  js << "],\"totals\":{\"stage_sum_seconds\":" << JsonNumber(r.stage_sum_seconds)
     << ",\"full_seconds\":" << JsonNumber(r.full_seconds)
     << ",\"full_gflop\":" << JsonNumber(r.full_gflop) << ",\"full_gflop_per_s\":"
     << JsonNumber(r.full_seconds > 0 ? r.full_gflop / r.full_seconds : 0)
     << "},\"peak_rss_bytes\":" << r.peak_rss_bytes
     << ",\"staged_peak_rss_bytes\":" << r.staged_peak_rss_bytes << "}";
  return js.str();
}

ProfileMode ParseProfileMode(const std::string& name) {
  if (name == "inference") return ProfileMode::kInference;
  if (name == "train") return ProfileMode::kTrainStep;
  throw InvalidArgument("unknown profile mode '" + name + "' (expected inference or train)");
}

}  // namespace m3vs::train
