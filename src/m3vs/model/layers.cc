#include "m3vs/model/layers.h"

#include <ATen/ATen.h>
#include <torch/nn/functional/activation.h>

namespace m3vs::model {
namespace {

namespace nn = torch::nn;

at::Tensor Cast(const at::Tensor& t, const at::Tensor& like) {
  return t.defined() ? t.to(like.scalar_type()) : t;
}

// BatchNorm with the module's parameters cast to x's dtype. Used only when the dtypes differ
// (mixed-precision inference); in training the dtypes agree and the module's forward runs.
template <typename BatchNorm>
at::Tensor BatchNormCast(const at::Tensor& x, BatchNorm& bn) {
  const auto& o = bn->options;
  return at::batch_norm(x,
                        Cast(bn->weight, x),
                        Cast(bn->bias, x),
                        Cast(bn->running_mean, x),
                        Cast(bn->running_var, x),
                        bn->is_training(),
                        o.momentum().value_or(0.1),
                        o.eps(),
                        /*cudnn_enabled=*/true);
}

}  // namespace

ConvBnReLU2dImpl::ConvBnReLU2dImpl(int64_t in_channels,
                                   int64_t out_channels,
                                   int64_t kernel,
                                   int64_t stride,
                                   int64_t padding,
                                   bool relu)
    : stride_(stride), padding_(padding), relu_(relu) {
  conv = register_module("conv",
                         nn::Conv2d(nn::Conv2dOptions(in_channels, out_channels, kernel)
                                        .stride(stride)
                                        .padding(padding)
                                        .bias(false)));
  bn = register_module("bn", nn::BatchNorm2d(out_channels));
}

at::Tensor ConvBnReLU2dImpl::forward(const at::Tensor& x) {
  at::Tensor y;
  if (x.scalar_type() == conv->weight.scalar_type()) {
    y = bn(conv(x));
  } else {
    y = BatchNormCast(at::conv2d(x, Cast(conv->weight, x), {}, stride_, padding_), bn);
  }
  return relu_ ? y.relu_() : y;
}

ConvBnReLU3dImpl::ConvBnReLU3dImpl(int64_t in_channels, int64_t out_channels, int64_t stride)
    : stride_(stride) {
  conv = register_module(
      "conv",
      nn::Conv3d(
          nn::Conv3dOptions(in_channels, out_channels, 3).stride(stride).padding(1).bias(false)));
  bn = register_module("bn", nn::BatchNorm3d(out_channels));
}

at::Tensor ConvBnReLU3dImpl::forward(const at::Tensor& x) {
  if (x.scalar_type() == conv->weight.scalar_type()) return bn(conv(x)).relu_();
  auto y = at::conv3d(x, Cast(conv->weight, x), {}, stride_, /*padding=*/1);
  return BatchNormCast(y, bn).relu_();
}

DeconvBnReLU3dImpl::DeconvBnReLU3dImpl(int64_t in_channels, int64_t out_channels) {
  deconv =
      register_module("0",
                      nn::ConvTranspose3d(nn::ConvTranspose3dOptions(in_channels, out_channels, 3)
                                              .stride(2)
                                              .padding(1)
                                              .output_padding(1)
                                              .bias(false)));
  bn = register_module("1", nn::BatchNorm3d(out_channels));
}

at::Tensor DeconvBnReLU3dImpl::forward(const at::Tensor& x) {
  if (x.scalar_type() == deconv->weight.scalar_type()) return bn(deconv(x)).relu_();
  // LibTorch 1.13's CPU (mkldnn) bf16 transposed convolution rejects valid weights ("expected
  // input to have <out> channels"), so on CPU this layer runs in float32 and casts back.
  const auto compute = x.is_cuda() ? x : x.to(deconv->weight.scalar_type());
  auto y = at::conv_transpose3d(compute,
                                Cast(deconv->weight, compute),
                                {},
                                /*stride=*/2,
                                /*padding=*/1,
                                /*output_padding=*/1)
               .to(x.scalar_type());
  return BatchNormCast(y, bn).relu_();
}

}  // namespace m3vs::model
