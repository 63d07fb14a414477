#include "m3vs/loss/vgg16.h"

#include <ATen/ATen.h>
#include <ATen/CPUGeneratorImpl.h>
#include <c10/core/GradMode.h>
#include <c10/util/Exception.h>
#include <torch/nn/modules/activation.h>
#include <torch/nn/modules/pooling.h>
#include <torch/serialize.h>

#include <algorithm>
#include <cmath>
#include <map>
#include <set>
#include <sstream>

#include "m3vs/loss/vgg16_winograd.h"
#include "m3vs/util/cpu_features.h"
#include "m3vs/util/errors.h"
#include "m3vs/util/file_utils.h"
#include "m3vs/util/logging.h"
#include "m3vs/util/tensor_checks.h"

namespace m3vs::loss {
namespace {

// torchvision cfgs["D"]: channel counts, 0 = 2x2 max-pool. Each conv is followed by a ReLU.
constexpr int kConfigD[] = {
    64, 64, 0, 128, 128, 0, 256, 256, 256, 0, 512, 512, 512, 0, 512, 512, 512, 0};

enum class Kind { kConv, kRelu, kPool };

std::vector<Kind> LayerKinds() {
  std::vector<Kind> kinds;
  for (int c : kConfigD) {
    if (c == 0) {
      kinds.push_back(Kind::kPool);
    } else {
      kinds.push_back(Kind::kConv);
      kinds.push_back(Kind::kRelu);
    }
  }
  return kinds;  // 31 entries, features[0] .. features[30]
}

std::string StripPrefix(const std::string& s, const std::string& prefix) {
  return s.rfind(prefix, 0) == 0 ? s.substr(prefix.size()) : s;
}

}  // namespace

int VggLayerStride(int layer_index) {
  switch (layer_index) {
    case 8:
      return 2;
    case 15:
      return 4;
    case 22:
      return 8;
    case 29:
      return 16;
  }
  throw InvalidArgument("VGG16 tap layer " + std::to_string(layer_index) +
                        " is not one of 8, 15, 22, 29");
}

Vgg16Impl::Vgg16Impl(uint64_t seed) {
  features_ = register_module("features", torch::nn::Sequential());
  int in_channels = 3;
  int index = 0;
  for (int c : kConfigD) {
    if (c == 0) {
      features_->push_back(torch::nn::MaxPool2d(torch::nn::MaxPool2dOptions(2).stride(2)));
      ++index;
      continue;
    }
    torch::nn::Conv2d conv(torch::nn::Conv2dOptions(in_channels, c, /*kernel_size=*/3).padding(1));
    features_->push_back(conv);
    features_->push_back(torch::nn::ReLU(torch::nn::ReLUOptions().inplace(true)));
    conv_indices_.push_back(index);
    convs_.push_back(conv);
    index += 2;
    in_channels = c;
  }
  // torchvision VGG init: kaiming_normal_(mode="fan_out", nonlinearity="relu"), bias 0.
  auto generator = at::detail::createCPUGenerator(seed);
  torch::NoGradGuard no_grad;
  for (auto& conv : convs_) {
    auto& w = conv->weight;
    const double fan_out = static_cast<double>(w.size(0) * w.size(2) * w.size(3));
    w.normal_(0.0, std::sqrt(2.0 / fan_out), generator);
    conv->bias.zero_();
  }
  source_ = "random(seed=" + std::to_string(seed) + ")";
  is_random_ = true;
}

void Vgg16Impl::LoadWeights(const std::filesystem::path& path) {
  const std::string bytes = ReadFileToString(path);
  const std::vector<char> data(bytes.begin(), bytes.end());
  c10::IValue value;
  try {
    value = torch::pickle_load(data);
  } catch (const c10::Error& e) {
    throw CheckpointError(path.string() + ": not a torch.save file (" + e.what_without_backtrace() +
                          ")");
  }
  if (!value.isGenericDict()) {
    throw CheckpointError(path.string() +
                          ": expected a dict of tensors (as written by "
                          "tools/export_vgg16.py), got " +
                          value.tagKind());
  }
  std::map<std::string, at::Tensor> tensors;
  std::vector<std::string> unexpected;
  for (const auto& entry : value.toGenericDict()) {
    if (!entry.key().isString()) throw CheckpointError(path.string() + ": non-string key");
    const std::string key = entry.key().toStringRef();
    const std::string name = StripPrefix(StripPrefix(key, "module."), "features.");
    if (name.rfind("classifier.", 0) == 0) continue;
    if (!entry.value().isTensor()) {
      throw CheckpointError(path.string() + ": value of '" + key + "' is not a tensor");
    }
    tensors[name] = entry.value().toTensor();
  }
  // Validate everything first so that a failed load leaves the parameters untouched.
  std::vector<std::string> missing;
  std::vector<std::pair<at::Tensor*, at::Tensor>> assignments;
  std::set<std::string> used;
  for (size_t i = 0; i < convs_.size(); ++i) {
    const std::string prefix = std::to_string(conv_indices_[i]) + ".";
    for (auto* param : {&convs_[i]->weight, &convs_[i]->bias}) {
      const std::string name = prefix + (param == &convs_[i]->weight ? "weight" : "bias");
      const auto it = tensors.find(name);
      if (it == tensors.end()) {
        missing.push_back("features." + name);
        continue;
      }
      used.insert(name);
      if (it->second.sizes() != param->sizes()) {
        std::ostringstream os;
        os << path.string() << ": features." << name << " has shape " << it->second.sizes()
           << ", VGG16 expects " << param->sizes();
        throw CheckpointError(os.str());
      }
      assignments.emplace_back(param, it->second);
    }
  }
  for (const auto& [name, t] : tensors) {
    if (!used.count(name)) unexpected.push_back(name);
  }
  if (!missing.empty() || !unexpected.empty()) {
    std::string msg = path.string() + ": not a torchvision VGG16 state dict;";
    if (!missing.empty()) {
      msg += " missing " + std::to_string(missing.size()) + " keys (first: " + missing[0] + ")";
    }
    if (!unexpected.empty()) {
      msg += " unexpected " + std::to_string(unexpected.size()) + " keys (first: " + unexpected[0] +
             ")";
    }
    throw CheckpointError(msg);
  }
  torch::NoGradGuard no_grad;
  for (auto& [param, value] : assignments) param->copy_(value);
  source_ = "torchvision:" + path.string();
  is_random_ = false;
}

at::Tensor MaxPool2x2(const at::Tensor& x) {
  if (c10::GradMode::is_enabled() && x.requires_grad()) {
    return at::max_pool2d(x, /*kernel_size=*/{2, 2}, /*stride=*/{2, 2});  // its tie-breaking
  }
  const int64_t h = x.size(-2) / 2 * 2, w = x.size(-1) / 2 * 2;  // floor, as ceil_mode = false
  auto corner = [&](int64_t dy, int64_t dx) { return x.slice(-2, dy, h, 2).slice(-1, dx, w, 2); };
  return at::maximum(at::maximum(corner(0, 0), corner(0, 1)),
                     at::maximum(corner(1, 0), corner(1, 1)));
}

std::vector<at::Tensor> Vgg16Impl::forward(const at::Tensor& images,
                                           const std::vector<int>& layers) {
  CheckShape(images, {kAnyDim, 3, kAnyDim, kAnyDim}, "images");
  CheckFloating(images, "images");
  int deepest = -1;
  for (int l : layers) {
    const int stride = VggLayerStride(l);
    CheckArg(images.size(2) % stride == 0 && images.size(3) % stride == 0,
             "VGG16: image size must be a multiple of " + std::to_string(stride) + " for layer " +
                 std::to_string(l));
    deepest = std::max(deepest, l);
  }
  const auto opts = images.options().requires_grad(false);
  const auto mean =
      at::tensor({0.485, 0.456, 0.406}, opts.dtype(at::kDouble)).to(opts).view({1, 3, 1, 1});
  const auto stdev =
      at::tensor({0.229, 0.224, 0.225}, opts.dtype(at::kDouble)).to(opts).view({1, 3, 1, 1});
  // Computes in the parameters' dtype (a bf16 VGG runs bf16 convolutions); taps come back in the
  // images' dtype.
  at::Tensor x = ((images - mean) / stdev)
                     .to(convs_.front()->weight.scalar_type())
                     .contiguous(at::MemoryFormat::ChannelsLast);
  std::map<int, at::Tensor> taps;
  const auto kinds = LayerKinds();
  auto tapped = [&](int relu) { return std::count(layers.begin(), layers.end(), relu) > 0; };
  bool done = false;
  if (!c10::GradMode::is_enabled() && x.device().is_cpu() && x.scalar_type() == at::kFloat) {
    // Frozen and float32 on the CPU: oneDNN's Winograd convolutions (vgg16_winograd.h).
    std::vector<VggStep> steps;
    size_t conv = 0;
    for (int i = 0; i <= deepest; ++i) {
      if (kinds[i] == Kind::kConv) {
        steps.push_back({convs_[conv]->weight, convs_[conv]->bias, tapped(i + 1)});  // its ReLU
        ++conv;
      } else if (kinds[i] == Kind::kPool) {
        steps.push_back({});
      }
    }
    if (auto outs = winograd_->Run(x, steps)) {
      size_t next = 0;
      for (int i = 0; i <= deepest; ++i) {
        if (kinds[i] == Kind::kRelu && tapped(i)) taps[i] = (*outs)[next++];
      }
      done = true;
    }
  }
  size_t conv = 0;
  for (int i = 0; !done && i <= deepest; ++i) {
    switch (kinds[i]) {
      case Kind::kConv:
        x = convs_[conv++]->forward(x);
        break;
      case Kind::kRelu:
        x = at::relu_(x);
        break;
      case Kind::kPool:
        x = MaxPool2x2(x);
        break;
    }
    if (kinds[i] == Kind::kRelu && tapped(i)) taps[i] = x;
  }
  std::vector<at::Tensor> out;
  for (int l : layers) out.push_back(taps.at(l).to(images.scalar_type()));  // no copy if same
  return out;
}

Vgg16 MakeVgg16(const std::optional<std::filesystem::path>& weights, uint64_t seed) {
  Vgg16 vgg(seed);
  if (weights) {
    vgg->LoadWeights(*weights);
  } else {
    LogWarning(
        "**********************************************************************************\n"
        "VGG16: no weights file given; using RANDOM weights (" +
        vgg->source() +
        ").\n"
        "The feature-wise loss then compares random features, NOT the paper's ImageNet VGG16.\n"
        "Convert torchvision's weights with tools/export_vgg16.py and pass the file.\n"
        "**********************************************************************************");
  }
  FreezeVgg16(vgg, c10::Device(c10::kCPU), at::kFloat);
  return vgg;
}

void FreezeVgg16(Vgg16& vgg, const c10::Device& device, at::ScalarType dtype) {
  // bf16 on a CPU without native bf16: oneDNN would emulate it (1.6-2.1x slower than float32).
  // With AVX512-BF16 but no AMX: the float32 Winograd VGG16 (vgg16_winograd.h) is faster, at the
  // 640x512 training step 0.58-0.62 -> 0.52-0.60 s for 0.1 GiB more (the float32 taps).
  if (device.is_cpu() && dtype == at::kBFloat16 &&
      (!HostHasNativeBf16() || (VggWinogradEnabled() && !HostCpu().amx_bf16))) {
    dtype = at::kFloat;
  }
  vgg->to(device, dtype);
  vgg->eval();
  for (auto& p : vgg->parameters()) p.requires_grad_(false);
}

const at::Tensor& VggFeatures::Get(int layer) const {
  for (size_t i = 0; i < layers.size(); ++i) {
    if (layers[i] == layer) return maps[i];
  }
  throw InvalidArgument("VggFeatures: layer " + std::to_string(layer) + " was not computed");
}

VggFeatures ComputeVggFeatures(Vgg16& vgg,
                               const at::Tensor& images,
                               std::vector<int> layers,
                               int64_t views_per_chunk) {
  CheckShape(images, {kAnyDim, kAnyDim, 3, kAnyDim, kAnyDim}, "images");
  CheckArg(views_per_chunk > 0, "ComputeVggFeatures: views_per_chunk must be > 0");
  std::sort(layers.begin(), layers.end());
  layers.erase(std::unique(layers.begin(), layers.end()), layers.end());
  VggFeatures result;
  result.layers = layers;
  if (layers.empty()) return result;
  const int64_t b = images.size(0);
  const int64_t v = images.size(1);
  const auto flat = images.reshape({b * v, 3, images.size(3), images.size(4)});
  torch::NoGradGuard no_grad;
  std::vector<std::vector<at::Tensor>> chunks(layers.size());
  for (int64_t start = 0; start < b * v; start += views_per_chunk) {
    const auto outs =
        vgg->forward(flat.narrow(0, start, std::min(views_per_chunk, b * v - start)), layers);
    for (size_t i = 0; i < layers.size(); ++i) chunks[i].push_back(outs[i]);
  }
  for (size_t i = 0; i < layers.size(); ++i) {
    const auto all = at::cat(chunks[i], 0);  // (B * V, C, h, w)
    result.maps.push_back(all.view({b, v, all.size(1), all.size(2), all.size(3)}));
  }
  return result;
}

}  // namespace m3vs::loss
