#include "m3vs/model/feature_net.h"

#include <ATen/ATen.h>
#include <c10/core/GradMode.h>

#include "m3vs/util/errors.h"
#include "m3vs/util/tensor_checks.h"

namespace m3vs::model {
namespace {

namespace nn = torch::nn;

nn::Conv2d Conv1x1(int64_t in_channels, int64_t out_channels) {
  return nn::Conv2d(nn::Conv2dOptions(in_channels, out_channels, 1).bias(true));
}

// A plain Conv2d that also accepts inputs of another floating dtype (bf16 inference).
at::Tensor ApplyConv(nn::Conv2d& conv, const at::Tensor& x, int64_t padding = 0) {
  if (!conv->is_training() && !c10::GradMode::is_enabled()) {
    return Conv2dInference(x,
                           conv->weight.to(x.scalar_type()),
                           conv->bias.to(x.scalar_type()),
                           /*stride=*/1,
                           padding,
                           /*relu=*/false);
  }
  if (x.scalar_type() == conv->weight.scalar_type()) return conv(x);
  return at::conv2d(x,
                    conv->weight.to(x.scalar_type()),
                    conv->bias.to(x.scalar_type()),
                    /*stride=*/1,
                    padding);
}

// Bilinear resize to (height, width), align_corners = false (the release's F.interpolate with
// scale factor 2 or 0.5 on even sizes).
at::Tensor Resize(const at::Tensor& x, int64_t height, int64_t width) {
  return at::upsample_bilinear2d(x, {height, width}, /*align_corners=*/false);
}

}  // namespace

std::string ToString(FeatureNetKind kind) {
  switch (kind) {
    case FeatureNetKind::kRelease:
      return "release";
    case FeatureNetKind::kPlain:
      return "plain";
    case FeatureNetKind::kPaper:
      return "paper";
  }
  return "?";
}

FeatureNetKind ParseFeatureNetKind(const std::string& name) {
  if (name == "release" || name == "pyramid") return FeatureNetKind::kRelease;
  if (name == "plain") return FeatureNetKind::kPlain;
  if (name == "paper") return FeatureNetKind::kPaper;
  throw InvalidArgument("unknown feature net '" + name +
                        "' (expected paper, release (alias pyramid) or plain)");
}

PyramidFeatureNetImpl::PyramidFeatureNetImpl() {
  conv0 = register_module("conv0", ConvBnReLU2d(3, 8, 3, 1, 1));
  conv1 = register_module("conv1", ConvBnReLU2d(8, 8, 3, 1, 1));
  conv2 = register_module("conv2", ConvBnReLU2d(8, 16, 5, 2, 2));
  conv3 = register_module("conv3", ConvBnReLU2d(16, 16, 3, 1, 1));
  conv4 = register_module("conv4", ConvBnReLU2d(16, 16, 3, 1, 1));
  conv5 = register_module("conv5", ConvBnReLU2d(16, 32, 5, 2, 2));
  conv6 = register_module("conv6", ConvBnReLU2d(32, 32, 3, 1, 1));
  conv7 = register_module("conv7", ConvBnReLU2d(32, 32, 3, 1, 1));
  conv8 = register_module("conv8", ConvBnReLU2d(32, 64, 5, 2, 2));
  conv9 = register_module("conv9", ConvBnReLU2d(64, 64, 3, 1, 1));
  conv10 = register_module("conv10", ConvBnReLU2d(64, 64, 3, 1, 1));
  conv11 = register_module("conv11", ConvBnReLU2d(64, 128, 5, 2, 2));
  conv12 = register_module("conv12", Conv1x1(128, 64));
  conv13 = register_module("conv13", Conv1x1(64, 32));
  conv14 = register_module("conv14", Conv1x1(16, 32));
}

at::Tensor PyramidFeatureNetImpl::forward(const at::Tensor& x, int64_t views) {
  CheckShape(x, {kAnyDim, 3, kAnyDim, kAnyDim}, "images");
  CheckArg(x.size(2) % 16 == 0 && x.size(3) % 16 == 0,
           "PyramidFeatureNet: H and W must be multiples of 16");
  const int64_t n = views;
  auto c2 = conv2(conv1(conv0(x, n), n), n);                           // (B, 16, H/2, W/2)
  auto c5 = conv5(conv4(conv3(c2, n), n), n);                          // (B, 32, H/4, W/4)
  auto c8 = conv8(conv7(conv6(c5, n), n), n);                          // (B, 64, H/8, W/8)
  auto c11 = conv11(conv10(conv9(c8, n), n), n);                       // (B, 128, H/16, W/16)
  auto u = Resize(ApplyConv(conv12, c11), c8.size(2), c8.size(3));     // (B, 64, H/8, W/8)
  auto v = Resize(ApplyConv(conv13, u + c8), c5.size(2), c5.size(3));  // (B, 32, H/4, W/4)
  auto w = Resize(ApplyConv(conv14, c2), c5.size(2), c5.size(3));      // (B, 32, H/4, W/4)
  return c5 + v + w;
}

PlainFeatureNetImpl::PlainFeatureNetImpl() {
  conv0 = register_module("conv0", ConvBnReLU2d(3, 8, 3, 1, 1));
  conv1 = register_module("conv1", ConvBnReLU2d(8, 8, 3, 1, 1));
  conv2 = register_module("conv2", ConvBnReLU2d(8, 16, 5, 2, 2));
  conv3 = register_module("conv3", ConvBnReLU2d(16, 16, 3, 1, 1));
  conv4 = register_module("conv4", ConvBnReLU2d(16, 16, 3, 1, 1));
  conv5 = register_module("conv5", ConvBnReLU2d(16, 32, 5, 2, 2));
  conv6 = register_module("conv6", ConvBnReLU2d(32, 32, 3, 1, 1));
  feature =
      register_module("feature", nn::Conv2d(nn::Conv2dOptions(32, 32, 3).padding(1).bias(true)));
}

at::Tensor PlainFeatureNetImpl::forward(const at::Tensor& x, int64_t views) {
  CheckShape(x, {kAnyDim, 3, kAnyDim, kAnyDim}, "images");
  CheckArg(x.size(2) % 4 == 0 && x.size(3) % 4 == 0,
           "PlainFeatureNet: H and W must be multiples of 4");
  const int64_t n = views;
  auto y = conv4(conv3(conv2(conv1(conv0(x, n), n), n), n), n);
  return ApplyConv(feature, conv6(conv5(y, n), n), /*padding=*/1);
}

PaperFeatureNetImpl::PaperFeatureNetImpl() {
  // Layer widths follow MVSNet's (8, 16, 32, 64 per scale); the stride-2 layers use 5x5 kernels
  // as MVSNet and the release do, the others 3x3.
  conv1 = register_module("conv1", ConvBnReLU2d(3, 8, 3, 1, 1));
  conv2 = register_module("conv2", ConvBnReLU2d(8, 8, 3, 1, 1));
  conv3 = register_module("conv3", ConvBnReLU2d(8, 16, 5, 2, 2));
  conv4 = register_module("conv4", ConvBnReLU2d(16, 16, 3, 1, 1));
  conv5 = register_module("conv5", ConvBnReLU2d(16, 16, 3, 1, 1));
  conv6 = register_module("conv6", ConvBnReLU2d(16, 32, 5, 2, 2));
  conv7 = register_module("conv7", ConvBnReLU2d(32, 32, 3, 1, 1));
  conv8 = register_module("conv8", ConvBnReLU2d(32, 32, 3, 1, 1));
  conv9 = register_module("conv9", ConvBnReLU2d(32, 64, 5, 2, 2));
  conv10 = register_module("conv10", ConvBnReLU2d(64, 64, 3, 1, 1));
  conv11 = register_module("conv11", ConvBnReLU2d(64, 64, 3, 1, 1));
  lateral4 = register_module("lateral4", Conv1x1(64 + 32, 32));
  lateral2 = register_module("lateral2", Conv1x1(32 + 16, 16));
  fuse = register_module("fuse", Conv1x1(16 + 32, kFeatureChannels));
}

PaperFeatureNetImpl::Levels PaperFeatureNetImpl::ForwardLevels(const at::Tensor& x, int64_t views) {
  CheckShape(x, {kAnyDim, 3, kAnyDim, kAnyDim}, "images");
  CheckArg(x.size(2) % 8 == 0 && x.size(3) % 8 == 0,
           "PaperFeatureNet: H and W must be multiples of 8");
  const int64_t n = views;
  Levels l;
  l.f1 = conv2(conv1(x, n), n);
  l.f2 = conv5(conv4(conv3(l.f1, n), n), n);
  l.f4 = conv8(conv7(conv6(l.f2, n), n), n);
  l.f8 = conv11(conv10(conv9(l.f4, n), n), n);
  const auto up8 = Resize(l.f8, l.f4.size(2), l.f4.size(3));
  l.t4 = ApplyConv(lateral4, at::cat({up8, l.f4}, 1));
  const auto up4 = Resize(l.t4, l.f2.size(2), l.f2.size(3));
  l.t2 = ApplyConv(lateral2, at::cat({up4, l.f2}, 1));
  const auto down2 = Resize(l.t2, l.t4.size(2), l.t4.size(3));
  l.out = ApplyConv(fuse, at::cat({down2, l.t4}, 1));
  return l;
}

at::Tensor PaperFeatureNetImpl::forward(const at::Tensor& x, int64_t views) {
  return ForwardLevels(x, views).out;
}

}  // namespace m3vs::model
