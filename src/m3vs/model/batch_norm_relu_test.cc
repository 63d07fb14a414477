#include "m3vs/model/batch_norm_relu.h"

#include <ATen/ATen.h>
#include <torch/csrc/autograd/grad_mode.h>

#include <string>
#include <vector>

#include "m3vs/model/layers.h"
#include "m3vs/util/errors.h"

#include "tests/testing.h"

namespace m3vs::model {
namespace {

struct Case {
  std::vector<int64_t> shape;
  at::ScalarType dtype;
  bool relu;
};

std::string Name(const Case& c) {
  std::string s = std::string(c.dtype == at::kFloat ? "float32" : "bf16") +
                  (c.relu ? " relu" : " no relu") + " shape";
  for (auto d : c.shape) s += " " + std::to_string(d);
  return s;
}

// Values, running statistics, and the gradients of x, weight and bias against at::batch_norm
// (training) and relu in float64 on the same inputs. The shapes give one block with a tail, two
// blocks (4440 > 4096 values per plane), and several planes per channel. Each channel has its own
// offset far from zero (a mean 30 standard deviations out), where one-pass sums of squares in
// float32 would lose the variance.
TEST(BatchNormRelu, EqualsFloat64BatchNormAndReluInValuesStatisticsAndGradients) {
  std::vector<Case> cases;
  for (auto dtype : {at::kFloat, at::kBFloat16}) {
    for (bool relu : {true, false}) {
      for (auto shape : {std::vector<int64_t>{2, 3, 5, 6, 7},
                         std::vector<int64_t>{1, 2, 3, 40, 37},
                         std::vector<int64_t>{3, 4, 9}}) {
        cases.push_back({shape, dtype, relu});
      }
    }
  }
  for (const auto& c : cases) {
    SCOPED_TRACE(Name(c));
    at::manual_seed(11);
    const int64_t ch = c.shape[1];
    std::vector<int64_t> channel_shape(c.shape.size(), 1);
    channel_shape[1] = ch;
    const auto offset = (at::arange(ch, at::kDouble) * 7.0 - 9.0).view(channel_shape);
    const auto spread = (at::arange(ch, at::kDouble) * 0.1 + 0.3).view(channel_shape);
    // Centred near the offset, so the ReLU cuts about half of every channel after normalising.
    const auto x = (at::randn(c.shape, at::kDouble) * spread + offset).to(c.dtype);
    const auto weight = at::rand({ch}) + 0.5, bias = at::rand({ch}) - 0.5;
    const auto rm = at::rand({ch}), rv = at::rand({ch}) + 0.5;
    const auto up = at::randn(c.shape).to(c.dtype);

    auto xf = x.clone().requires_grad_(), wf = weight.clone().requires_grad_(),
         bf = bias.clone().requires_grad_();
    auto rmf = rm.clone(), rvf = rv.clone();
    const auto y = BatchNormReluTraining(xf, wf, bf, rmf, rvf, 0.1, 1e-5, c.relu);
    ASSERT_EQ(y.scalar_type(), c.dtype);
    ASSERT_EQ(y.sizes(), x.sizes());
    ASSERT_TRUE(y.grad_fn() &&
                y.grad_fn()->name().find("BatchNormReluFunction") != std::string::npos);
    (y.to(at::kDouble) * up.to(at::kDouble)).sum().backward();

    auto xd = x.to(at::kDouble).requires_grad_(), wd = weight.to(at::kDouble).requires_grad_(),
         bd = bias.to(at::kDouble).requires_grad_();
    auto rmd = rm.to(at::kDouble), rvd = rv.to(at::kDouble);
    auto yd = at::batch_norm(xd, wd, bd, rmd, rvd, true, 0.1, 1e-5, false);
    if (c.relu) yd = yd.relu();
    (yd * up.to(at::kDouble)).sum().backward();

    // bfloat16 stores 8 significant bits: its outputs and input gradient round to 2^-9 of their
    // size; the statistics and parameter gradients are float32 sums either way.
    const double tol = c.dtype == at::kFloat ? 1e-5 : 1e-2;
    const double scale = xd.grad().abs().max().item<double>();
    EXPECT_ALLCLOSE(y.to(at::kDouble), yd, tol, tol);
    EXPECT_ALLCLOSE(xf.grad().to(at::kDouble), xd.grad(), tol, tol * scale);
    EXPECT_ALLCLOSE(wf.grad().to(at::kDouble), wd.grad(), 1e-4, 1e-4);
    EXPECT_ALLCLOSE(bf.grad().to(at::kDouble), bd.grad(), 1e-4, 1e-4);
    EXPECT_ALLCLOSE(rmf.to(at::kDouble), rmd, 1e-6, 1e-6);
    EXPECT_ALLCLOSE(rvf.to(at::kDouble), rvd, 1e-5, 1e-6);
    if (c.relu) {  // the mask: exactly zero where the float64 pre-activation is clearly negative
      const auto pre = at::batch_norm(x.to(at::kDouble),
                                      weight.to(at::kDouble),
                                      bias.to(at::kDouble),
                                      {},
                                      {},
                                      true,
                                      0.1,
                                      1e-5,
                                      false);
      EXPECT_TRUE(y.to(at::kDouble).masked_select(pre < -1e-3).eq(0).all().item<bool>());
      EXPECT_TRUE(y.to(at::kDouble).masked_select(pre > 1e-3).gt(0).all().item<bool>());
    }
  }
}

TEST(BatchNormRelu, AppliesOnlyWhereItsKernelRuns) {
  const auto v = at::ones({3});
  EXPECT_TRUE(BatchNormReluApplies(at::ones({1, 3, 2}), v, v, v, v));
  EXPECT_TRUE(BatchNormReluApplies(at::ones({1, 3, 2}, at::kBFloat16), v, v, v, v));
  EXPECT_FALSE(BatchNormReluApplies(at::ones({1, 3, 1}), v, v, v, v));  // one value per channel
  EXPECT_FALSE(BatchNormReluApplies(at::ones({1, 3, 2}, at::kDouble), v, v, v, v));
  EXPECT_FALSE(BatchNormReluApplies(at::ones({1, 3, 2}), at::ones({3}, at::kDouble), v, v, v));
  EXPECT_FALSE(BatchNormReluApplies(at::ones({1, 3, 2}), v, v, at::Tensor(), v));
  EXPECT_FALSE(BatchNormReluApplies(at::ones({1, 4, 2}), v, v, v, v));  // C mismatch
  EXPECT_THROW(
      BatchNormReluTraining(at::ones({1, 3, 1}), v, v, v.clone(), v.clone(), 0.1, 1e-5, true),
      InvalidArgument);
}

// ConvBnReLU3d and DeconvBnReLU3d in training end in the fused node and match the modules'
// own BatchNorm and ReLU: values, gradients, running statistics, num_batches_tracked.
TEST(BatchNormRelu, TrainingLayersEndInTheFusedNodeAndMatchTheModules) {
  at::manual_seed(3);
  ConvBnReLU3d conv(4, 6, 1);
  DeconvBnReLU3d deconv(6, 4);
  conv->train();
  deconv->train();
  auto x = at::randn({2, 4, 8, 8, 8}).requires_grad_();
  const auto y = deconv->forward(conv->forward(x));
  ASSERT_TRUE(y.grad_fn() && y.grad_fn()->name().find("BatchNormReluFunction") != std::string::npos)
      << (y.grad_fn() ? y.grad_fn()->name() : "no node");
  const auto up = at::randn(y.sizes());
  (y * up).sum().backward();

  ConvBnReLU3d conv_ref(4, 6, 1);
  DeconvBnReLU3d deconv_ref(6, 4);
  {
    torch::NoGradGuard no_grad;
    conv_ref->conv->weight.copy_(conv->conv->weight);
    deconv_ref->deconv->weight.copy_(deconv->deconv->weight);
  }
  auto xr = x.detach().clone().requires_grad_();
  const auto h = conv_ref->bn(at::conv3d(xr, conv_ref->conv->weight, {}, 1, 1)).relu();
  const auto yr =
      deconv_ref->bn(at::conv_transpose3d(h, deconv_ref->deconv->weight, {}, 2, 1, 1)).relu();
  (yr * up).sum().backward();
  EXPECT_ALLCLOSE(y, yr, 1e-5, 1e-5);
  EXPECT_ALLCLOSE(x.grad(), xr.grad(), 1e-4, 1e-5);
  EXPECT_ALLCLOSE(conv->conv->weight.grad(), conv_ref->conv->weight.grad(), 1e-4, 1e-4);
  EXPECT_ALLCLOSE(conv->bn->weight.grad(), conv_ref->bn->weight.grad(), 1e-4, 1e-4);
  EXPECT_ALLCLOSE(deconv->bn->bias.grad(), deconv_ref->bn->bias.grad(), 1e-4, 1e-4);
  EXPECT_ALLCLOSE(conv->bn->running_var, conv_ref->bn->running_var, 1e-6, 1e-6);
  EXPECT_ALLCLOSE(deconv->bn->running_mean, deconv_ref->bn->running_mean, 1e-6, 1e-6);
  EXPECT_EQ(conv->bn->num_batches_tracked.item<int64_t>(), 1);
  EXPECT_EQ(deconv->bn->num_batches_tracked.item<int64_t>(), 1);
}

}  // namespace
}  // namespace m3vs::model
