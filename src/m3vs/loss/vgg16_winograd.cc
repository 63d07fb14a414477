#include "m3vs/loss/vgg16_winograd.h"

#include <ATen/ATen.h>

#include <cstdlib>
#include <cstring>
#include <mutex>
#include <string>
#include <unordered_map>
#include <utility>

#include "m3vs/util/errors.h"
#include "m3vs/util/logging.h"
#include "m3vs/util/tensor_checks.h"

#if M3VS_HAVE_DNNL
#include <dnnl.hpp>
#endif

namespace m3vs::loss {

bool VggWinogradEnabled() {
#if M3VS_HAVE_DNNL
  const char* env = std::getenv("M3VS_VGG_WINOGRAD");
  return env == nullptr || std::string(env) != "0";
#else
  return false;
#endif
}

#if M3VS_HAVE_DNNL

namespace {

using dnnl::memory;
using Tag = memory::format_tag;
constexpr auto kF32 = memory::data_type::f32;

// The weights a plan was built for: their storage and version, so an update rebuilds it.
struct WeightId {
  const void* data = nullptr;
  int64_t version = 0;
  bool operator==(const WeightId& o) const { return data == o.data && version == o.version; }
};
WeightId IdOf(const at::Tensor& t) {
  return t.defined() ? WeightId{t.data_ptr(), static_cast<int64_t>(t._version())} : WeightId{};
}

}  // namespace

// One oneDNN primitive per step (plus a reorder where a conv wants another source layout), the
// activation buffers' layouts, and the convolutions' weights.
struct VggWinograd::Plan {
  dnnl::engine engine{dnnl::engine::kind::cpu, 0};
  dnnl::stream stream{engine};
  std::vector<int64_t> x_sizes;
  std::vector<std::pair<WeightId, WeightId>> ids;
  std::vector<bool> taps;

  struct Item {
    dnnl::primitive primitive;
    int src = 0, dst = 0;  // activation buffers
    // Convolutions only: the weights in the layout their primitive wants (Winograd's
    // transformed 6x6 tiles, 4x their size: 122 MB up to layer 22, made with the plan and held;
    // making them on every call cost 0.1 s of a 2 s step), their bytes, and the bias.
    memory weights;
    at::Tensor weight_bytes;
    memory bias;
    memory::desc scratchpad;  // its working memory, allocated per call
    bool tap = false;         // reorder dst into a channels-last tensor afterwards
    bool winograd = false;
  };
  std::vector<memory::desc> buffers;  // buffer 0: x, nhwc
  std::vector<Item> items;

  bool Matches(const at::Tensor& x, const std::vector<VggStep>& steps) const {
    if (x.sizes().vec() != x_sizes || steps.size() != ids.size()) return false;
    for (size_t i = 0; i < steps.size(); ++i) {
      if (!(ids[i].first == IdOf(steps[i].weight)) || !(ids[i].second == IdOf(steps[i].bias)) ||
          taps[i] != steps[i].tap) {
        return false;
      }
    }
    return true;
  }

  Plan(const at::Tensor& x, const std::vector<VggStep>& steps) : x_sizes(x.sizes().vec()) {
    const memory::dim n = x.size(0);
    memory::dim c = x.size(1), h = x.size(2), w = x.size(3);
    buffers.push_back(memory::desc({n, c, h, w}, kF32, Tag::nhwc));
    for (const auto& step : steps) {
      ids.emplace_back(IdOf(step.weight), IdOf(step.bias));
      taps.push_back(step.tap);
      Item item;
      item.tap = step.tap;
      const memory::desc src = buffers.back();
      if (!step.weight.defined()) {  // 2x2 max pool, floor
        const memory::desc dst({n, c, h / 2, w / 2}, kF32, Tag::any);
        const dnnl::pooling_forward::desc d(dnnl::prop_kind::forward_inference,
                                            dnnl::algorithm::pooling_max,
                                            src,
                                            dst,
                                            {2, 2},
                                            {2, 2},
                                            {0, 0},
                                            {0, 0});
        dnnl::primitive_attr attr;
        attr.set_scratchpad_mode(dnnl::scratchpad_mode::user);
        const dnnl::pooling_forward::primitive_desc pd(d, attr, engine);
        item.scratchpad = pd.scratchpad_desc();
        item.primitive = dnnl::pooling_forward(pd);
        h /= 2;
        w /= 2;
        item.src = static_cast<int>(buffers.size()) - 1;
        buffers.push_back(pd.dst_desc());
        item.dst = static_cast<int>(buffers.size()) - 1;
        items.push_back(std::move(item));
        continue;
      }
      CheckShape(step.weight, {kAnyDim, c, 3, 3}, "VggWinograd weight");
      const memory::dim k = step.weight.size(0);
      const memory::desc any_src({n, c, h, w}, kF32, Tag::any),
          any_weights({k, c, 3, 3}, kF32, Tag::any), bias_desc({k}, kF32, Tag::x),
          any_dst({n, k, h, w}, kF32, Tag::any);
      dnnl::post_ops relu;
      relu.append_eltwise(1.f, dnnl::algorithm::eltwise_relu, 0.f, 0.f);
      dnnl::primitive_attr attr;
      attr.set_post_ops(relu);
      // The scratchpad (Winograd's transformed tiles) from ATen's allocator for each call, not
      // held by oneDNN between calls.
      attr.set_scratchpad_mode(dnnl::scratchpad_mode::user);
      auto make = [&](dnnl::algorithm algorithm) {
        const dnnl::convolution_forward::desc d(dnnl::prop_kind::forward_inference,
                                                algorithm,
                                                any_src,
                                                any_weights,
                                                bias_desc,
                                                any_dst,
                                                {1, 1},
                                                {1, 1},
                                                {1, 1});
        return dnnl::convolution_forward::primitive_desc(d, attr, engine);
      };
      // Winograd where oneDNN has it (AVX-512), else its direct kernel, still without layout
      // changes between layers.
      dnnl::convolution_forward::primitive_desc pd;
      try {
        pd = make(dnnl::algorithm::convolution_winograd);
        item.winograd = true;
      } catch (const dnnl::error&) {
        pd = make(dnnl::algorithm::convolution_direct);
      }
      if (pd.src_desc() != src) {  // a layout change before this conv (the first one)
        Item reorder;
        reorder.src = static_cast<int>(buffers.size()) - 1;
        buffers.push_back(pd.src_desc());
        reorder.dst = static_cast<int>(buffers.size()) - 1;
        dnnl::primitive_attr reorder_attr;
        reorder_attr.set_scratchpad_mode(dnnl::scratchpad_mode::user);
        const dnnl::reorder::primitive_desc rpd(
            engine, buffers[reorder.src], engine, buffers[reorder.dst], reorder_attr);
        reorder.primitive = dnnl::reorder(rpd);
        reorder.scratchpad = rpd.scratchpad_desc();
        items.push_back(std::move(reorder));
      }
      const auto weight = step.weight.to(at::kFloat).contiguous();
      memory user(memory::desc({k, c, 3, 3}, kF32, Tag::oihw), engine, weight.data_ptr());
      item.weight_bytes = at::empty({static_cast<int64_t>(pd.weights_desc().get_size())},
                                    x.options().dtype(at::kByte));
      item.weights = memory(pd.weights_desc(), engine, item.weight_bytes.data_ptr());
      dnnl::reorder(user, item.weights).execute(stream, user, item.weights);
      stream.wait();  // `weight` may be a temporary copy
      item.bias = memory(bias_desc, engine);
      const auto bias =
          step.bias.defined() ? step.bias.to(at::kFloat).contiguous() : at::zeros({k}, at::kFloat);
      CheckShape(bias, {k}, "VggWinograd bias");
      std::memcpy(item.bias.get_data_handle(), bias.data_ptr(), sizeof(float) * k);
      item.primitive = dnnl::convolution_forward(pd);
      item.scratchpad = pd.scratchpad_desc();
      item.src = static_cast<int>(buffers.size()) - 1;
      buffers.push_back(pd.dst_desc());
      item.dst = static_cast<int>(buffers.size()) - 1;
      items.push_back(std::move(item));
      c = k;
    }
  }

  // All images of x (N, C, H, W) channels-last.
  std::vector<at::Tensor> Run(const at::Tensor& x) {
    auto taps = EmptyTaps(x.options(), x.size(0));
    for (int64_t image = 0; image < x.size(0); ++image) RunImage(x, image, taps);
    return taps;
  }

  // One image (a plan is built for N = 1: Winograd's transformed tiles of three 640x512 images
  // added 0.6 GiB to the training step's peak), its taps written into taps_out[i][image].
  void RunImage(const at::Tensor& x, int64_t image, const std::vector<at::Tensor>& taps_out) {
    std::vector<at::Tensor> storage(buffers.size());  // each buffer's bytes, freed after use
    std::vector<memory> mems(buffers.size());
    storage[0] = x[image];
    mems[0] = memory(buffers[0], engine, storage[0].data_ptr());
    size_t next_tap = 0;
    for (const auto& item : items) {
      storage[item.dst] = at::empty({static_cast<int64_t>(buffers[item.dst].get_size())},
                                    x.options().dtype(at::kByte));
      mems[item.dst] = memory(buffers[item.dst], engine, storage[item.dst].data_ptr());
      std::unordered_map<int, memory> args{{DNNL_ARG_SRC, mems[item.src]},
                                           {DNNL_ARG_DST, mems[item.dst]}};
      if (item.weights) {
        args.emplace(DNNL_ARG_WEIGHTS, item.weights);
        args.emplace(DNNL_ARG_BIAS, item.bias);
      }
      at::Tensor scratch;
      if (item.scratchpad.get_size() > 0) {
        scratch = at::empty({static_cast<int64_t>(item.scratchpad.get_size())},
                            x.options().dtype(at::kByte));
        args.emplace(DNNL_ARG_SCRATCHPAD, memory(item.scratchpad, engine, scratch.data_ptr()));
      }
      item.primitive.execute(stream, args);
      if (item.src != 0) {
        storage[item.src] = at::Tensor();
        mems[item.src] = memory();
      }
      if (item.tap) {
        const auto& out = taps_out.at(next_tap++);
        memory out_mem(
            memory::desc(buffers[item.dst].dims(), kF32, Tag::nhwc), engine, out[image].data_ptr());
        dnnl::reorder(mems[item.dst], out_mem).execute(stream, mems[item.dst], out_mem);
      }
    }
    stream.wait();
  }

  // The taps of a whole batch of n images: (n, C, h, w), channels-last.
  std::vector<at::Tensor> EmptyTaps(const at::TensorOptions& options, int64_t n) const {
    std::vector<at::Tensor> out;
    for (const auto& item : items) {
      if (!item.tap) continue;
      const auto dims = buffers[item.dst].dims();
      out.push_back(at::empty({n, dims[1], dims[2], dims[3]},
                              options.memory_format(at::MemoryFormat::ChannelsLast)));
    }
    return out;
  }
};

VggWinograd::VggWinograd() = default;
VggWinograd::~VggWinograd() = default;

std::optional<std::vector<at::Tensor>> VggWinograd::Run(const at::Tensor& x,
                                                        const std::vector<VggStep>& steps) {
  if (!VggWinogradEnabled() || !x.device().is_cpu() || x.scalar_type() != at::kFloat ||
      x.dim() != 4 || x.size(0) == 0) {
    return std::nullopt;
  }
  const auto xc = x.contiguous(at::MemoryFormat::ChannelsLast);
  std::lock_guard<std::mutex> lock(mutex_);
  try {
    const auto first = xc.narrow(0, 0, 1);
    if (!plan_ || !plan_->Matches(first, steps)) {
      plan_.reset();
      plan_ = std::make_unique<Plan>(first, steps);
    }
    return plan_->Run(xc);
  } catch (const dnnl::error& e) {
    static std::once_flag warned;
    std::call_once(warned, [&] {
      LogWarning(std::string("VGG16: oneDNN cannot run it here (") + e.what() +
                 "); it runs through ATen");
    });
    plan_.reset();
    return std::nullopt;
  }
}

int VggWinograd::winograd_convolutions() {
  std::lock_guard<std::mutex> lock(mutex_);
  if (!plan_) return 0;
  int n = 0;
  for (const auto& item : plan_->items) n += item.winograd ? 1 : 0;
  return n;
}

#else  // no oneDNN in this build: VGG16 runs through ATen

struct VggWinograd::Plan {};
VggWinograd::VggWinograd() = default;
VggWinograd::~VggWinograd() = default;
std::optional<std::vector<at::Tensor>> VggWinograd::Run(const at::Tensor&,
                                                        const std::vector<VggStep>&) {
  return std::nullopt;
}
int VggWinograd::winograd_convolutions() { return 0; }

#endif

}  // namespace m3vs::loss
