#include "m3vs/model/normal_depth.h"

#include <ATen/ATen.h>
#include <torch/serialize.h>

#include <cmath>
#include <cstdlib>
#include <string>
#include <vector>

#include "m3vs/geometry/projection.h"
#include "m3vs/model/m3vsnet.h"
#include "m3vs/util/errors.h"
#include "m3vs/util/file_utils.h"

#include "tests/testing.h"

namespace m3vs::model {
namespace {

constexpr int64_t kH = 33, kW = 41;

at::Tensor TestK() {
  return at::tensor({60.0, 0.0, 20.0, 0.0, 62.0, 16.0, 0.0, 0.0, 1.0}, at::kDouble).view({1, 3, 3});
}

at::Tensor Rays() {  // (1, 3, H, W): K^-1 (x, y, 1)
  return geometry::DepthToCameraPoints(at::ones({1, kH, kW}, at::kDouble), TestK());
}

// Depth of the plane n . X = offset seen through every pixel: (1, H, W).
at::Tensor PlaneDepth(const at::Tensor& n, double offset) {
  return offset / (Rays() * n.view({1, 3, 1, 1})).sum(1);
}

TEST(DepthToNormalsTest, SlantedPlaneGivesItsNormalEverywhere) {
  auto n = at::tensor({0.3, -0.2, -1.0}, at::kDouble);
  n = n / n.norm();
  auto depth = PlaneDepth(n, 5.0 * n[2].item<double>());  // through (0, 0, 5)
  ASSERT_TRUE((depth > 0).all().item<bool>());
  auto normals = DepthToNormals(depth, TestK());
  ASSERT_EQ(normals.sizes(), (at::IntArrayRef{1, 3, kH, kW}));
  EXPECT_ALLCLOSE(normals, n.view({1, 3, 1, 1}).expand({1, 3, kH, kW}), 1e-9, 1e-9);
}

TEST(DepthToNormalsTest, FrontoParallelPlaneFacesTheCamera) {
  auto depth = at::full({2, kH, kW}, 3.0, at::kFloat);
  auto normals = DepthToNormals(depth, TestK().to(at::kFloat).expand({2, 3, 3}));
  auto expected = at::tensor({0.0f, 0.0f, -1.0f}).view({1, 3, 1, 1}).expand({2, 3, kH, kW});
  EXPECT_ALLCLOSE(normals, expected, 1e-6, 1e-6);
  EXPECT_EQ(normals.scalar_type(), at::kFloat);
}

TEST(DepthToNormalsTest, SphereGivesRadialNormals) {
  // Sphere of radius 5 centred on the optical axis at depth 10 (half-angle 30 degrees); the image
  // (half-diagonal 23 degrees) sees only its near cap.
  const double radius = 5.0, cz = 10.0;
  auto k =
      at::tensor({60.0, 0.0, 20.0, 0.0, 60.0, 16.0, 0.0, 0.0, 1.0}, at::kDouble).view({1, 3, 3});
  auto rays = geometry::DepthToCameraPoints(at::ones({1, kH, kW}, at::kDouble), k);
  // |s r - c|^2 = R^2, c = (0, 0, cz): s^2 |r|^2 - 2 s cz r_z + cz^2 - R^2 = 0 (near root).
  auto a = rays.pow(2).sum(1), bq = -2 * cz * rays.select(1, 2);
  auto disc = bq.pow(2) - 4 * a * (cz * cz - radius * radius);
  ASSERT_TRUE((disc > 0).all().item<bool>());
  auto s = (-bq - disc.sqrt()) / (2 * a);
  auto depth = s * rays.select(1, 2);
  auto points = rays * s.unsqueeze(1);
  auto center = at::tensor({0.0, 0.0, cz}, at::kDouble).view({1, 3, 1, 1});
  auto expected = (points - center) / radius;  // outward = toward the camera on the near cap
  auto normals = DepthToNormals(depth, k);
  auto inner = [](const at::Tensor& t) { return t.narrow(2, 1, kH - 2).narrow(3, 1, kW - 2); };
  auto cos_angle = (inner(normals) * inner(expected)).sum(1);
  EXPECT_GT(cos_angle.min().item<double>(), std::cos(2e-3));  // < 0.12 degree everywhere
  // The pixel on the axis is symmetric: exact.
  EXPECT_NEAR(normals[0][2][16][20].item<double>(), -1.0, 1e-12);
  // Border pixels use the pairs they have and are still close.
  EXPECT_GT((normals * expected).sum(1).min().item<double>(), std::cos(0.05));
}

TEST(DepthToNormalsTest, InvalidDepthGivesZeroNormalAndDoesNotLeak) {
  auto depth = at::full({1, kH, kW}, 4.0, at::kDouble);
  depth[0][10][10] = 0.0;
  auto normals = DepthToNormals(depth, TestK());
  EXPECT_EQ(normals[0].select(1, 10).select(1, 10).abs().sum().item<double>(), 0.0);
  // Its neighbours ignore it and stay exact.
  EXPECT_NEAR(normals[0][2][10][11].item<double>(), -1.0, 1e-12);
  EXPECT_NEAR(normals[0][2][9][9].item<double>(), -1.0, 1e-12);
}

TEST(NormalsToDepthTest, PlaneIsReproducedForAnyImage) {
  auto n = at::tensor({-0.25, 0.35, -1.0}, at::kDouble);
  n = n / n.norm();
  auto depth = PlaneDepth(n, 4.0 * n[2].item<double>());  // through (0, 0, 4)
  auto normals = DepthToNormals(depth, TestK());
  auto image = at::rand({1, 3, kH, kW}, at::kDouble);
  auto refined = NormalsToDepth(depth, normals, TestK(), image, /*alpha1=*/5.0);
  EXPECT_ALLCLOSE(refined, depth, 1e-10, 1e-10);
}

// Straightforward per-pixel version of paper Eqs. 4-7, for cross-checking.
at::Tensor NaiveNormalsToDepth(const at::Tensor& depth,
                               const at::Tensor& normals,
                               const at::Tensor& k,
                               const at::Tensor& image,
                               double alpha1) {
  auto kinv = at::inverse(k[0]);
  auto d = depth[0], n = normals[0], img = image[0];
  auto out = depth.clone();
  auto ray = [&](int64_t x, int64_t y) {
    return at::matmul(kinv, at::tensor({double(x), double(y), 1.0}, at::kDouble));
  };
  for (int64_t y = 0; y < kH; ++y) {
    for (int64_t x = 0; x < kW; ++x) {
      double num = 0, den = 0;
      for (int64_t dy = -1; dy <= 1; ++dy) {
        for (int64_t dx = -1; dx <= 1; ++dx) {
          const int64_t cx = x + dx, cy = y + dy;
          if ((dx == 0 && dy == 0) || cx < 0 || cy < 0 || cx >= kW || cy >= kH) continue;
          auto nc = n.select(1, cy).select(1, cx);
          if (nc.abs().sum().item<double>() == 0) continue;
          auto pc = ray(cx, cy) * d[cy][cx];
          const double denom = (nc * ray(x, y)).sum().item<double>();
          if (std::abs(denom) < 1e-3) continue;
          const double z = (nc * pc).sum().item<double>() / denom;
          if (z <= 0) continue;
          const double grad = (img.select(1, cy).select(1, cx) - img.select(1, y).select(1, x))
                                  .abs()
                                  .mean()
                                  .item<double>();
          const double wgt = std::exp(-alpha1 * grad);
          num += wgt * z;
          den += wgt;
        }
      }
      if (den > 0) out[0][y][x] = num / den;
    }
  }
  return out;
}

TEST(NormalsToDepthTest, MatchesNaiveEightNeighbourWeightedSum) {
  // A curved, noisy surface: the 8 predictions differ, so weights and denominators matter.
  auto rays = Rays();
  auto depth = 5.0 + 0.5 * at::sin(rays.select(1, 0) * 4.0) * at::cos(rays.select(1, 1) * 3.0) +
               0.05 * at::rand({1, kH, kW}, at::kDouble);
  auto normals = DepthToNormals(depth, TestK());
  auto image = at::rand({1, 3, kH, kW}, at::kDouble);
  for (double alpha1 : {0.1, 8.0}) {
    auto refined = NormalsToDepth(depth, normals, TestK(), image, alpha1);
    EXPECT_ALLCLOSE(
        refined, NaiveNormalsToDepth(depth, normals, TestK(), image, alpha1), 1e-10, 1e-10);
  }
  // With strong edge weights the result depends on the image (unlike the release's aliasing).
  auto a = NormalsToDepth(depth, normals, TestK(), image, 8.0);
  auto b = NormalsToDepth(depth, normals, TestK(), at::rand({1, 3, kH, kW}, at::kDouble), 8.0);
  EXPECT_GT((a - b).abs().max().item<double>(), 1e-4);
}

TEST(NormalsToDepthTest, IsDifferentiable) {
  auto rays = Rays().to(at::kFloat);
  auto depth = (5.0 + 0.3 * at::sin(rays.select(1, 0) * 3.0)).set_requires_grad(true);
  auto k = TestK().to(at::kFloat);
  auto normals = DepthToNormals(depth, k);
  auto refined = NormalsToDepth(depth, normals, k, at::rand({1, 3, kH, kW}), 0.1);
  (refined - depth).abs().sum().backward();
  ASSERT_TRUE(depth.grad().defined());
  EXPECT_TRUE(at::isfinite(depth.grad()).all().item<bool>());
  EXPECT_GT(depth.grad().abs().sum().item<double>(), 0.0);
}

TEST(NormalsToDepthTest, RejectsBadShapes) {
  auto depth = at::ones({1, kH, kW}, at::kDouble);
  auto normals = DepthToNormals(depth, TestK());
  EXPECT_THROW(NormalsToDepth(depth, normals.narrow(1, 0, 2), TestK(), at::rand({1, 3, kH, kW})),
               InvalidArgument);
  EXPECT_THROW(NormalsToDepth(depth, normals, TestK(), at::rand({1, 3, kH, kW}), -1.0),
               InvalidArgument);
  EXPECT_THROW(DepthToNormals(at::ones({kH, kW}), TestK()), InvalidArgument);
}

// The release variant against a Python re-creation of the release's compute_normal_by_depth and
// compute_depth_by_normal as they run (tools/release_reference_loss.py: aliased writes and the
// edge-aware weighted sum included), on a slanted, noisy 16 x 20 depth map.
TEST(NormalDepthRelease, MatchesThePythonRelease) {
  if (std::system("/usr/bin/python3 -c 'import torch' > /dev/null 2>&1") != 0)
    GTEST_SKIP() << "/usr/bin/python3 with torch not available";
  const auto dir = testing::CreateTestDir();
  const std::string cmd = "/usr/bin/python3 " +
                          (testing::SourceDir() / "tools" / "release_reference_loss.py").string() +
                          " " + dir.string() + " > /dev/null 2>&1";
  ASSERT_EQ(std::system(cmd.c_str()), 0) << cmd;
  const std::string bytes = ReadFileToString(dir / "release_loss.pt");
  const auto d = torch::pickle_load(std::vector<char>(bytes.begin(), bytes.end())).toGenericDict();
  const at::Tensor depth = d.at("depth").toTensor();
  at::Tensor k4 = d.at("intrinsics").toTensor().select(1, 0).clone();
  k4.narrow(1, 0, 2).div_(4);
  const at::Tensor normals = DepthToNormalsRelease(depth, k4);
  EXPECT_ALLCLOSE(normals, d.at("normals_release").toTensor(), 1e-5, 1e-5);
  const at::Tensor refined = NormalsToDepthRelease(depth, normals, k4);
  EXPECT_ALLCLOSE(refined, d.at("refined_release").toTensor(), 1e-5, 1e-3);
  // It differs from the paper's refinement of the same depth (which this test would not pass).
  const at::Tensor colour =
      d.at("imgs").toTensor().select(1, 0).slice(2, 1, 64, 4).slice(3, 1, 80, 4);
  const at::Tensor paper = NormalsToDepth(depth, DepthToNormals(depth, k4), k4, colour, 0.1);
  EXPECT_GT((paper - refined).abs().max().item<double>(), 0.1);
}

// The variant is a model option: stored in checkpoints (ToString / Parse), paper by default, and
// the model's refined depth follows it.
TEST(NormalDepthRelease, IsAModelOption) {
  M3vsNetOptions o;
  EXPECT_EQ(o.normal_depth_variant, NormalDepthVariant::kPaper);
  o.normal_depth_variant = NormalDepthVariant::kRelease;
  EXPECT_EQ(M3vsNetOptions::Parse(o.ToString()).normal_depth_variant, NormalDepthVariant::kRelease);
  // Options written before the key existed read as the paper's.
  EXPECT_EQ(M3vsNetOptions::Parse("normal_depth=1").normal_depth_variant,
            NormalDepthVariant::kPaper);
  EXPECT_THROW(ParseNormalDepthVariant("other"), InvalidArgument);
  torch::manual_seed(2);
  M3vsNet net(o);
  net->eval();
  const at::Tensor images = at::rand({1, 2, 3, 32, 64});
  const at::Tensor k = at::tensor({50.0f, 0.0f, 32.0f, 0.0f, 50.0f, 16.0f, 0.0f, 0.0f, 1.0f})
                           .view({1, 1, 3, 3})
                           .expand({1, 2, 3, 3});
  const at::Tensor e = at::eye(4).view({1, 1, 4, 4}).repeat({1, 2, 1, 1});
  const at::Tensor dv = at::linspace(2.0, 3.0, 8).view({1, 8});
  torch::NoGradGuard no_grad;
  const M3vsNetOutput out = net->forward({images, k, e, dv});
  at::Tensor k_ref = k.select(1, 0).clone();  // K of the 1/4 grid: rows 0 and 1 / 4
  k_ref.narrow(1, 0, 2).div_(4);
  const at::Tensor expected =
      NormalsToDepthRelease(out.depth, DepthToNormalsRelease(out.depth, k_ref), k_ref);
  EXPECT_ALLCLOSE(out.refined_depth, expected, 1e-5, 1e-5);
}

}  // namespace
}  // namespace m3vs::model
