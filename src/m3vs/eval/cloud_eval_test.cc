#include "m3vs/eval/cloud_eval.h"

#include <gtest/gtest.h>

#include <Eigen/Geometry>
#include <cmath>
#include <fstream>
#include <random>

#include "m3vs/eval/dtu_eval.h"
#include "m3vs/eval/error_cloud.h"
#include "m3vs/eval/nearest_neighbor.h"
#include "m3vs/eval/point_sampling.h"
#include "m3vs/eval/tnt_eval.h"
#include "m3vs/io/ply.h"
#include "m3vs/util/errors.h"

#include "tests/testing.h"

namespace m3vs::eval {
namespace {

using Points = std::vector<Eigen::Vector3f>;

Points RandomPoints(int n, float extent, uint32_t seed) {
  std::mt19937 rng(seed);
  std::uniform_real_distribution<float> u(0.f, extent);
  Points p(n);
  for (auto& x : p) x = Eigen::Vector3f(u(rng), u(rng), u(rng));
  return p;
}

// A planar grid z = z0 over [x0, x1) x [y0, y1) with the given spacing.
Points Grid(double x0, double x1, double y0, double y1, double spacing, double z0) {
  Points p;
  for (double x = x0; x < x1 - 1e-9; x += spacing)
    for (double y = y0; y < y1 - 1e-9; y += spacing) p.emplace_back(x, y, z0);
  return p;
}

// The documented greedy, by brute force, with the same seeded Fisher-Yates order.
std::vector<int64_t> Sorted(std::vector<int64_t> v) {
  std::sort(v.begin(), v.end());
  return v;
}

std::vector<int64_t> BruteForceReduce(const Points& pts, double radius, uint64_t seed) {
  const int64_t n = static_cast<int64_t>(pts.size());
  std::vector<uint32_t> order(n);
  for (int64_t i = 0; i < n; ++i) order[i] = static_cast<uint32_t>(i);
  std::mt19937_64 rng(seed);
  for (int64_t i = n - 1; i > 0; --i)
    std::swap(order[i], order[static_cast<int64_t>(rng() % static_cast<uint64_t>(i + 1))]);
  std::vector<uint8_t> alive(n, 1);
  std::vector<int64_t> kept;
  for (const uint32_t i : order) {
    if (!alive[i]) continue;
    kept.push_back(i);
    for (int64_t j = 0; j < n; ++j)
      if (j != i &&
          (pts[j].cast<double>() - pts[i].cast<double>()).squaredNorm() <= radius * radius)
        alive[j] = 0;
  }
  std::sort(kept.begin(), kept.end());
  return kept;
}

TEST(ReducePoints, EqualsTheSequentialGreedyForAnyThreadCount) {
  for (uint64_t seed : {0ull, 1ull, 99ull}) {
    const Points pts = RandomPoints(3000, 3.f, static_cast<uint32_t>(seed) + 5);
    const auto expected = BruteForceReduce(pts, 0.2, seed);
    EXPECT_EQ(Sorted(ReducePoints(pts, 0.2, seed, 1)), expected);
    EXPECT_EQ(Sorted(ReducePoints(pts, 0.2, seed, 2)), expected);
    EXPECT_EQ(Sorted(ReducePoints(pts, 0.2, seed, 7)), expected);
    EXPECT_LT(expected.size(), pts.size());
  }
  // Inclusive radius: points exactly 0.25 apart on a line (exact in binary) with radius 0.25.
  Points line;
  for (int i = 0; i < 8; ++i) line.emplace_back(0.25f * i, 0.f, 0.f);
  EXPECT_EQ(Sorted(ReducePoints(line, 0.25, 3, 2)), BruteForceReduce(line, 0.25, 3));
  EXPECT_LT(ReducePoints(line, 0.25, 3, 2).size(), 8u);
  EXPECT_EQ(ReducePoints(line, 0.24, 3, 2).size(), 8u);
  // Non-finite points are dropped; empty input is fine.
  Points with_nan = line;
  with_nan.emplace_back(std::nanf(""), 0.f, 0.f);
  for (int64_t i : ReducePoints(with_nan, 0.1, 0, 2)) EXPECT_LT(i, 8);
  EXPECT_TRUE(ReducePoints({}, 0.2, 0, 2).empty());
  EXPECT_THROW(ReducePoints(line, 0.0, 0, 2), InvalidArgument);
}

TEST(VoxelDownsample, AveragesPerOpen3dVoxel) {
  const Points pts = {{0, 0, 0}, {0.1f, 0, 0}, {1, 0, 0}};
  // origin = min - 0.25 = -0.25: voxels floor((x + 0.25) / 0.5) = 0, 0, 2.
  const Points out = VoxelDownsample(pts, 0.5);
  ASSERT_EQ(out.size(), 2u);
  EXPECT_NEAR(out[0].x(), 0.05f, 1e-7);
  EXPECT_NEAR(out[1].x(), 1.0f, 1e-7);
  EXPECT_TRUE(VoxelDownsample({}, 0.5).empty());
  EXPECT_THROW(VoxelDownsample(pts, -1.0), InvalidArgument);
}

TEST(NearestNeighbor, MatchesBruteForce) {
  const Points target = RandomPoints(2000, 1.f, 1), queries = RandomPoints(500, 1.2f, 2);
  const PointKdTree tree(&target);
  const std::vector<float> d = NearestDistances(tree, queries, nullptr, 2);
  for (size_t i = 0; i < queries.size(); ++i) {
    float best = 1e9f;
    for (const auto& t : target) best = std::min(best, (t - queries[i]).norm());
    ASSERT_NEAR(d[i], best, 1e-6f);
    int64_t index = -1;
    tree.Nearest(queries[i], &index);  // the index refers to the input order
    ASSERT_NEAR((target[index] - queries[i]).norm(), best, 1e-6f);
  }
  const Points empty;
  const PointKdTree none(&empty);
  EXPECT_TRUE(std::isinf(none.Nearest(Eigen::Vector3f::Zero())));
  // Both directions at once: queries -> target as above, and target -> queries.
  const auto both = NearestDistancesBothWays(queries, target, 2);
  EXPECT_EQ(both.a_to_b, d);
  ASSERT_EQ(both.b_to_a.size(), target.size());
  for (size_t i = 0; i < target.size(); i += 97) {
    float best = 1e9f;
    for (const auto& q : queries) best = std::min(best, (q - target[i]).norm());
    ASSERT_NEAR(both.b_to_a[i], best, 1e-6f);
  }
}

TEST(FScore, HandComputed) {
  const FScore f = ComputeFScore({0.1f, 0.5f, 1.0f, 2.0f}, {0.2f, 0.3f, 1.5f}, 1.0);
  EXPECT_DOUBLE_EQ(f.precision, 0.5);  // strict: 1.0 is not < 1.0
  EXPECT_DOUBLE_EQ(f.recall, 2.0 / 3.0);
  EXPECT_NEAR(f.fscore, 2 * 0.5 * (2.0 / 3.0) / (0.5 + 2.0 / 3.0), 1e-12);
  EXPECT_DOUBLE_EQ(ComputeFScore({5.f}, {5.f}, 1.0).fscore, 0.0);
  const DistanceStats s = ComputeDistanceStats({1.f, 2.f, 3.f, 30.f, std::nanf("")}, 20.0);
  EXPECT_EQ(s.evaluated, 4);
  EXPECT_EQ(s.used, 3);  // 30 >= 20 is discarded, not clamped
  EXPECT_DOUBLE_EQ(s.mean, 2.0);
  EXPECT_DOUBLE_EQ(s.median, 2.0);
  EXPECT_DOUBLE_EQ(ComputeDistanceStats({1.f, 2.f, 3.f, 4.f}).median, 2.5);
}

io::ObsMask FullMask() {
  io::ObsMask m;
  m.bb_min = Eigen::Vector3d(-20, -20, -5);
  m.bb_max = Eigen::Vector3d(20, 20, 40);
  m.resolution = 1.0;
  m.dims = {41, 41, 46};
  m.mask.assign(41 * 41 * 46, 1);
  return m;
}

DtuEvalOptions QuietDtu() {
  DtuEvalOptions o;
  o.threads = 2;
  return o;
}

TEST(DtuEval, SelfIsZeroAndAHalfMillimetreShiftIsHalfAMillimetre) {
  const Points stl = Grid(-10, 10, -10, 10, 0.25, 0.0);  // spacing > 0.2: the reduction keeps all
  const Eigen::Vector4d plane(0, 0, 1, 1);               // z > -1: everything above
  const DtuResult self = EvaluateDtu(stl, stl, FullMask(), plane, QuietDtu());
  EXPECT_EQ(self.reduced_points, static_cast<int64_t>(stl.size()));
  EXPECT_NEAR(self.accuracy.mean, 0.0, 1e-7);
  EXPECT_NEAR(self.completeness.mean, 0.0, 1e-7);
  EXPECT_NEAR(self.overall, 0.0, 1e-7);
  Points shifted = stl;
  for (auto& p : shifted) p.z() += 0.5f;
  const DtuResult r = EvaluateDtu(shifted, stl, FullMask(), plane, QuietDtu());
  EXPECT_NEAR(r.accuracy.mean, 0.5, 1e-6);
  EXPECT_NEAR(r.completeness.mean, 0.5, 1e-6);
  EXPECT_NEAR(r.overall, 0.5, 1e-6);
  // A dense reconstruction (0.05 mm) is reduced to ~0.2 mm first: accuracy stays exactly 0.5
  // (every kept point is above an STL point), completeness is 0.5 plus the in-plane gap.
  const Points dense_stl = Grid(-3, 3, -3, 3, 0.05, 0.0);
  Points dense = dense_stl;
  for (auto& p : dense) p.z() += 0.5f;
  const DtuResult d = EvaluateDtu(dense, dense_stl, FullMask(), plane, QuietDtu());
  EXPECT_LT(d.reduced_points, static_cast<int64_t>(dense.size()) / 8);
  EXPECT_NEAR(d.accuracy.mean, 0.5, 1e-5);
  EXPECT_GT(d.completeness.mean, 0.5);
  EXPECT_LT(d.completeness.mean, 0.535);  // < sqrt(0.5^2 + 0.2^2), the largest possible
}

TEST(DtuEval, MaskPlaneAndMaxDistanceSemantics) {
  const Points stl = Grid(-10, 10, -10, 10, 0.25, 0.0);
  Points pred = stl;
  for (auto& p : pred) p.z() += 0.5f;
  // An outlier 30 mm above, inside the mask: discarded (>= 20), not clamped.
  pred.emplace_back(0.f, 0.f, 30.f);
  // Mask only voxels with x index >= 20 (x >= -0.5 + ...): round((x + 20) / 1) >= 20 <=> x >= -0.5.
  io::ObsMask mask = FullMask();
  for (int64_t z = 0; z < mask.dims[2]; ++z)
    for (int64_t y = 0; y < mask.dims[1]; ++y)
      for (int64_t x = 0; x < 20; ++x) mask.mask[x + mask.dims[0] * (y + mask.dims[1] * z)] = 0;
  // Plane x > 0 for the STL points.
  const DtuResult r = EvaluateDtu(pred, stl, mask, Eigen::Vector4d(1, 0, 0, 0), QuietDtu());
  int64_t in_mask = 0, above = 0;
  for (const auto& p : pred) in_mask += p.x() >= -0.5f;
  for (const auto& p : stl) above += p.x() > 0.f;
  EXPECT_EQ(r.data_in_mask, in_mask);
  EXPECT_EQ(r.stl_above_plane, above);
  EXPECT_EQ(r.accuracy.evaluated, in_mask);
  EXPECT_EQ(r.accuracy.used, in_mask - 1);
  EXPECT_NEAR(r.accuracy.mean, 0.5, 1e-6);
  EXPECT_NEAR(r.completeness.mean, 0.5, 1e-6);
  // Points far outside BB + patch are not in data_in.
  pred.emplace_back(500.f, 0.f, 0.f);
  EXPECT_EQ(EvaluateDtu(pred, stl, mask, Eigen::Vector4d(1, 0, 0, 0), QuietDtu()).data_in,
            static_cast<int64_t>(pred.size()) - 1);
  // Error clouds: one accuracy value per reduced point, NaN outside the mask.
  DtuEvalOptions keep = QuietDtu();
  keep.keep_errors = true;
  const DtuResult k = EvaluateDtu(pred, stl, mask, Eigen::Vector4d(1, 0, 0, 0), keep);
  ASSERT_EQ(k.accuracy_errors.size(), k.reduced.size());
  ASSERT_EQ(k.completeness_errors.size(), stl.size());
  const io::PointCloud c = ColorByError(k.reduced, k.accuracy_errors, 10.0, 20.0);
  int blue = 0, green = 0;
  for (const auto& col : c.colors) {
    blue += col[0] == 0 && col[1] == 0 && col[2] == 255;
    green += col[0] == 0 && col[1] == 255 && col[2] == 0;
  }
  EXPECT_EQ(blue, static_cast<int>(k.reduced.size() - k.data_in_mask));
  EXPECT_EQ(green, 1);  // the 30 mm outlier
}

TEST(DtuEval, BadInputsGiveTypedErrors) {
  const Points stl = Grid(-5, 5, -5, 5, 0.25, 0.0);
  const Eigen::Vector4d plane(0, 0, 1, 1);
  EXPECT_THROW(EvaluateDtu({}, stl, FullMask(), plane, QuietDtu()), DataError);
  EXPECT_THROW(EvaluateDtu(stl, {}, FullMask(), plane, QuietDtu()), DataError);
  io::ObsMask bad = FullMask();
  bad.mask.pop_back();
  EXPECT_THROW(EvaluateDtu(stl, stl, bad, plane, QuietDtu()), DataError);
  // A cloud in another frame: nothing falls into the mask.
  Points far = stl;
  for (auto& p : far) p.x() += 1000.f;
  EXPECT_THROW(EvaluateDtu(far, stl, FullMask(), plane, QuietDtu()), EmptyObsMaskError);
  // Bad ground truth is a plain DataError, not the reconstruction's empty-mask case that
  // `reconstruct` turns into a warning.
  try {
    EvaluateDtu(stl, stl, FullMask(), Eigen::Vector4d(0, 0, -1, -1), QuietDtu());
    ADD_FAILURE() << "no exception";
  } catch (const EmptyObsMaskError&) {
    ADD_FAILURE() << "nothing above the plane is not an empty-mask error";
  } catch (const DataError&) {
  }
  EXPECT_THROW(EvaluateDtu(stl, stl, FullMask(), Eigen::Vector4d(0, 0, -1, -1), QuietDtu()),
               DataError);  // nothing above the plane
  EXPECT_THROW(EvaluateDtu(stl, stl, FullMask(), Eigen::Vector4d::Zero(), QuietDtu()), DataError);
  DtuEvalOptions o = QuietDtu();
  o.max_dist = 0;
  EXPECT_THROW(EvaluateDtu(stl, stl, FullMask(), plane, o), InvalidArgument);
  EXPECT_EQ(DtuScanPaths("/d", 1).stl, std::filesystem::path("/d/Points/stl/stl001_total.ply"));
  EXPECT_EQ(DtuScanPaths("/d", 24).obs_mask, std::filesystem::path("/d/ObsMask/ObsMask24_10.mat"));
  EXPECT_EQ(DtuReconstructionPath("/r", "mvsnet", 9), std::filesystem::path("/r/mvsnet009_l3.ply"));
}

// A batch finds m3vs's own outputs (reconstruct's scanN/cloud.ply, fuse's scanN.ply), the DTU
// name first when both exist, and names every file it tried when there is none.
TEST(DtuEval, BatchLookupAcceptsTheNamesM3vsWrites) {
  const auto dir = m3vs::testing::CreateTestDir();
  const auto touch = [](const std::filesystem::path& p) {
    std::filesystem::create_directories(p.parent_path());
    std::ofstream(p) << "ply\n";
  };
  touch(dir / "scan1" / "cloud.ply");
  touch(dir / "scan4.ply");
  touch(dir / "scan009" / "cloud.ply");
  touch(dir / "scan110" / "cloud.ply");
  touch(dir / "mvsnet024_l3.ply");
  touch(dir / "scan24" / "cloud.ply");
  EXPECT_EQ(FindDtuReconstruction(dir, "mvsnet", 1), dir / "scan1" / "cloud.ply");
  EXPECT_EQ(FindDtuReconstruction(dir, "mvsnet", 4), dir / "scan4.ply");
  EXPECT_EQ(FindDtuReconstruction(dir, "mvsnet", 9), dir / "scan009" / "cloud.ply");
  EXPECT_EQ(FindDtuReconstruction(dir, "mvsnet", 110), dir / "scan110" / "cloud.ply");
  EXPECT_EQ(FindDtuReconstruction(dir, "mvsnet", 24), dir / "mvsnet024_l3.ply");
  EXPECT_EQ(DtuReconstructionCandidates(dir, "m", 110).size(), 3u);  // scan110 = scan%03d
  try {
    FindDtuReconstruction(dir, "mvsnet", 15);
    FAIL() << "no DataError";
  } catch (const DataError& e) {
    const std::string what = e.what();
    for (const auto& p : DtuReconstructionCandidates(dir, "mvsnet", 15))
      EXPECT_NE(what.find(p.string()), std::string::npos) << p;
  }
}

CropVolume Square() {
  CropVolume c;
  c.orthogonal_axis = 2;
  c.axis_min = -1;
  c.axis_max = 1;
  c.polygon = {{-0.1, -0.1, 0}, {1.1, -0.1, 0}, {1.1, 1.1, 0}, {-0.1, 1.1, 0}};
  return c;
}

TEST(TntEval, CropVolumeFollowsOpen3d) {
  const CropVolume c = Square();
  EXPECT_TRUE(c.Contains({0.5, 0.5, 0}));
  EXPECT_TRUE(c.Contains({0.5, 0.5, 1.0}));  // axis bounds are inclusive
  EXPECT_FALSE(c.Contains({0.5, 0.5, 1.01}));
  EXPECT_FALSE(c.Contains({1.2, 0.5, 0}));
  EXPECT_FALSE(c.Contains({0.5, -0.2, 0}));
  const std::string json = R"({"class_name": "SelectionPolygonVolume", "version_major": 1,
      "version_minor": 0, "orthogonal_axis": "Y", "axis_min": -2.5, "axis_max": 3.0,
      "bounding_polygon": [[0, 0, 0], [1, 0, 0], [1, 0, 1], [0, 0, 1]]})";
  const CropVolume y = ParseCropVolume(json, "c.json");
  EXPECT_EQ(y.orthogonal_axis, 1);
  EXPECT_TRUE(y.Contains({0.5, 2.9, 0.5}));
  EXPECT_FALSE(y.Contains({0.5, 3.1, 0.5}));
  EXPECT_THROW(ParseCropVolume("{", "c.json"), FormatError);
  EXPECT_THROW(
      ParseCropVolume(R"({"orthogonal_axis": "Y", "axis_min": 0, "axis_max": 1})", "c.json"),
      FormatError);
  EXPECT_THROW(ParseCropVolume(R"({"orthogonal_axis": "W", "axis_min": 0, "axis_max": 1,
      "bounding_polygon": [[0, 0, 0], [1, 0, 0], [1, 0, 1]]})",
                               "c.json"),
               FormatError);
}

TEST(TntEval, PrecisionRecallOnAHalfCoveredPlane) {
  const Points gt = Grid(0, 1, 0, 1, 0.01, 0.0);
  // The reconstruction covers x < 0.5 (exactly on the GT grid), in a frame moved by T^-1, plus
  // far points that the crop removes.
  Eigen::Matrix4d t = Eigen::Matrix4d::Identity();
  t.topLeftCorner<3, 3>() = Eigen::AngleAxisd(0.3, Eigen::Vector3d(0, 0, 1)).toRotationMatrix();
  t.topRightCorner<3, 1>() = Eigen::Vector3d(2, -1, 0.5);
  const Eigen::Matrix4d inv = t.inverse();
  Points pred;
  for (const auto& p : gt) {
    if (p.x() >= 0.495f) continue;
    pred.push_back(
        (inv.topLeftCorner<3, 3>() * p.cast<double>() + inv.topRightCorner<3, 1>()).cast<float>());
  }
  const size_t half = pred.size();
  for (int i = 0; i < 100; ++i) {
    const Eigen::Vector3d far(5.0 + i, 0, 0);
    pred.push_back((inv.topLeftCorner<3, 3>() * far + inv.topRightCorner<3, 1>()).cast<float>());
  }
  TntEvalOptions o;
  o.tau = 0.015;
  o.threads = 2;
  const TntResult r = EvaluateTnt(pred, gt, Square(), t, o);
  EXPECT_EQ(r.pred_cropped, static_cast<int64_t>(half));
  EXPECT_NEAR(r.score.precision, 1.0, 1e-12);
  // Voxels of tau / 2 < the 0.01 grid keep every point; GT points within tau of x = 0.49 are
  // recalled.
  EXPECT_EQ(r.gt_evaluated, static_cast<int64_t>(gt.size()));
  int64_t recalled = 0;
  for (const auto& p : gt) recalled += p.x() < 0.49f + 0.015f;  // up to x = 0.50
  EXPECT_NEAR(r.score.recall, static_cast<double>(recalled) / gt.size(), 1e-12);
  EXPECT_NEAR(r.score.fscore, 2 * r.score.recall / (1 + r.score.recall), 1e-12);
  EXPECT_THROW(EvaluateTnt({}, gt, Square(), t, o), DataError);
  Points outside = {{50.f, 50.f, 50.f}};
  EXPECT_THROW(EvaluateTnt(outside, gt, Square(), Eigen::Matrix4d::Identity(), o), DataError);
}

TEST(TntEval, ReadMatrix4) {
  const auto dir = m3vs::testing::CreateTestDir();
  {
    std::ofstream f(dir / "t.txt");
    f << "1 0 0 2\n0 1 0 3\n0 0 1 4\n0 0 0 1\n";
  }
  const Eigen::Matrix4d m = ReadMatrix4(dir / "t.txt");
  EXPECT_EQ(m(0, 3), 2.0);
  EXPECT_EQ(m(2, 3), 4.0);
  {
    std::ofstream f(dir / "bad.txt");
    f << "1 0 0 2\n0 1 0 3\n0 0 1 4\n0 0 0\n";
  }
  EXPECT_THROW(ReadMatrix4(dir / "bad.txt"), FormatError);
  {
    std::ofstream f(dir / "word.txt");
    f << "1 0 0 2\n0 1 0 3\n0 0 1 4\n0 0 0 x\n";
  }
  EXPECT_THROW(ReadMatrix4(dir / "word.txt"), FormatError);
  EXPECT_THROW(ReadMatrix4(dir / "missing.txt"), IoError);
}

TEST(CloudEval, PlainModeAndErrorClouds) {
  const Points gt = Grid(0, 2, 0, 2, 0.05, 0.0);
  Points pred = gt;
  for (auto& p : pred) p.z() += 0.01f;
  CloudEvalOptions o;
  o.taus = {0.005, 0.02};
  o.keep_errors = true;
  o.threads = 2;
  const CloudEvalResult r = EvaluateClouds(pred, gt, o);
  EXPECT_NEAR(r.accuracy.mean, 0.01, 1e-6);
  EXPECT_NEAR(r.completeness.mean, 0.01, 1e-6);
  ASSERT_EQ(r.fscores.size(), 2u);
  EXPECT_DOUBLE_EQ(r.fscores[0].fscore, 0.0);
  EXPECT_DOUBLE_EQ(r.fscores[1].fscore, 1.0);
  EXPECT_THROW(EvaluateClouds({}, gt, o), DataError);
  const auto dir = m3vs::testing::CreateTestDir();
  WriteErrorCloud(
      WithSuffix(dir / "err.ply", "_acc"), r.pred_evaluated_points, r.accuracy_errors, 0.04, 1.0);
  const io::PointCloud back = io::ReadPly(dir / "err_acc.ply");
  ASSERT_EQ(back.size(), pred.size());
  ASSERT_EQ(back.colors.size(), pred.size());
  EXPECT_EQ(back.colors[0][0], 255);  // a quarter of the way to red: (255, 191, 191)
  EXPECT_EQ(back.colors[0][1], 191);
}

}  // namespace
}  // namespace m3vs::eval
