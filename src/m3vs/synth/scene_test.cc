// Unit tests of the analytic pieces: intersections, signed distances, cameras, GT sampling,
// view selection and the ObsMask.
#include "m3vs/synth/scene.h"

#include <gtest/gtest.h>
#include <opencv2/core.hpp>

#include <Eigen/LU>
#include <cmath>

#include "m3vs/synth/ground_truth.h"
#include "m3vs/synth/render.h"
#include "m3vs/synth/rig.h"

namespace m3vs::synth {
namespace {

TEST(SynthScene, SphereIntersectionIsAnalytic) {
  Primitive s;
  s.type = PrimitiveType::kSphere;
  s.center = Eigen::Vector3d(0, 0, 600);
  s.radius = 50;
  const Hit hit =
      IntersectPrimitive(s, Eigen::Vector3d::Zero(), Eigen::Vector3d(0, 0, 1), 1e-6, 1e30);
  ASSERT_TRUE(hit.valid());
  EXPECT_DOUBLE_EQ(hit.t, 550.0);
  EXPECT_NEAR(hit.normal.z(), -1.0, 1e-12);
  // Unnormalised direction: t scales inversely.
  const Hit hit2 =
      IntersectPrimitive(s, Eigen::Vector3d::Zero(), Eigen::Vector3d(0, 0, 2), 1e-6, 1e30);
  EXPECT_DOUBLE_EQ(hit2.t, 275.0);
  // Seen from inside (the backdrop), the far side.
  s.type = PrimitiveType::kBackdrop;
  const Hit inside = IntersectPrimitive(s, s.center, Eigen::Vector3d(1, 0, 0), 1e-6, 1e30);
  ASSERT_TRUE(inside.valid());
  EXPECT_DOUBLE_EQ(inside.t, 50.0);
  EXPECT_NEAR(inside.normal.x(), -1.0, 1e-12);
}

TEST(SynthScene, RandomRaysHitTheSurfaceTheyReport) {
  const Scene scene = MakeRandomScene(3, 1);
  Rng rng(11);
  const Eigen::Vector3d origin(0, -500, 400);
  int object_hits = 0;
  for (int i = 0; i < 4000; ++i) {
    const Eigen::Vector3d target(
        rng.Uniform(-150, 150), rng.Uniform(-150, 150), rng.Uniform(-10, 150));
    const Eigen::Vector3d d = target - origin;
    const Hit hit = scene.Intersect(origin, d);
    ASSERT_TRUE(hit.valid());  // the backdrop encloses everything
    const Primitive& p = scene.primitives[hit.primitive];
    const Eigen::Vector3d x = origin + hit.t * d;
    ASSERT_NEAR(p.SignedDistance(x), 0.0, 1e-7) << p.ToString();
    EXPECT_NEAR(hit.normal.norm(), 1.0, 1e-9);
    // The normal is the SDF gradient (numerically), except on edges.
    const double h = 1e-4;
    Eigen::Vector3d grad;
    for (int k = 0; k < 3; ++k) {
      Eigen::Vector3d e = Eigen::Vector3d::Zero();
      e[k] = h;
      grad[k] = (p.SignedDistance(x + e) - p.SignedDistance(x - e)) / (2 * h);
    }
    if (p.IsObject()) {
      ++object_hits;
      if (std::abs(grad.norm() - 1.0) < 1e-3) {
        EXPECT_GT(grad.dot(hit.normal), 0.999);
      }
    }
    // Nothing is hit before: points a bit in front of the hit are outside every object.
    const Eigen::Vector3d before = origin + 0.999 * hit.t * d;
    for (const Primitive& q : scene.primitives) {
      if (q.IsObject()) {
        EXPECT_GT(q.SignedDistance(before), 0.0);
      }
    }
  }
  EXPECT_GT(object_hits, 500);
}

TEST(SynthScene, DeterministicAndCoversTheTextureClaims) {
  const Scene a = MakeRandomScene(5, 2), b = MakeRandomScene(5, 2), c = MakeRandomScene(6, 2);
  EXPECT_EQ(a.ToString(), b.ToString());
  EXPECT_NE(a.ToString(), c.ToString());
  for (uint64_t seed = 1; seed <= 20; ++seed) {
    const Scene s = MakeRandomScene(seed, 1);
    bool noise = false, pattern = false, flat = false;
    for (const Primitive& p : s.primitives) {
      if (!p.IsObject()) continue;
      noise |= p.material.texture == TextureType::kNoise;
      pattern |= p.material.texture == TextureType::kStripes ||
                 p.material.texture == TextureType::kCheckers;
      flat |= p.material.texture == TextureType::kFlat;
      EXPECT_LE(std::hypot(p.center.x(), p.center.y()), 130.0);
    }
    EXPECT_TRUE(noise && pattern && flat) << s.ToString();
    EXPECT_LT(s.object_radius, 260.0);
  }
}

TEST(SynthRig, CamerasLookAtTheTargetWithDtuIntrinsics) {
  RigOptions rig;
  const std::vector<Eigen::Matrix4d> poses = MakeRigPoses(rig);
  ASSERT_EQ(poses.size(), 49u);
  for (const Eigen::Matrix4d& E : poses) {
    io::MvsCamera cam;
    cam.K = DtuIntrinsics(1600, 1200);
    cam.cam_from_world = E;
    const Eigen::Matrix3d R = E.topLeftCorner<3, 3>();
    EXPECT_NEAR((R * R.transpose() - Eigen::Matrix3d::Identity()).norm(), 0, 1e-12);
    EXPECT_NEAR(R.determinant(), 1.0, 1e-12);
    double u, v, z;
    ASSERT_TRUE(Project(cam, Eigen::Vector3d(0, 0, rig.look_at_height), &u, &v, &z));
    EXPECT_TRUE(InFrame({1600, 1200}, u, v));
    EXPECT_NEAR(u, kDtuCx, 1e-6);
    EXPECT_NEAR(v, kDtuCy, 1e-6);
    EXPECT_NEAR(z, rig.distance, 1e-9);
    EXPECT_GT(cam.Center().z(), 20.0);  // above the table
    // Image "down" points towards the ground.
    EXPECT_LT(R.row(1).z(), 0.0);
    // RayDirection has camera z = 1.
    const Eigen::Vector3d d = RayDirection(cam, 100, 900);
    EXPECT_NEAR((R * d).z(), 1.0, 1e-12);
  }
  // Training cams exactly as DTU's Cameras/train (full K -> x0.5 -> crop (80, 44) -> x0.25).
  const io::MvsCamera train = TrainingImageCamera(poses[0], 640, 512).Scaled(0.25, 0.25);
  EXPECT_NEAR(train.K(0, 0), 2892.33 / 8, 1e-9);
  EXPECT_NEAR(train.K(0, 2), 82.900625, 1e-9);
  EXPECT_NEAR(train.K(1, 2), 66.383875, 1e-9);
}

TEST(SynthRender, DepthIsZDepthNotRayLength) {
  Scene scene;
  Primitive ground;
  ground.type = PrimitiveType::kGround;
  ground.radius = 1000;
  scene.primitives.push_back(ground);
  // A camera 600 mm above the ground looking straight down (built by hand: LookAt needs a
  // non-vertical view): x = world x, y = world -y, z = world -z.
  io::MvsCamera cam;
  cam.K = DtuIntrinsics(64, 48);
  cam.cam_from_world.topLeftCorner<3, 3>() << 1, 0, 0, 0, -1, 0, 0, 0, -1;
  cam.cam_from_world.topRightCorner<3, 1>() = Eigen::Vector3d(0, 0, 600);
  const DepthRender r = RenderDepth(scene, cam, {64, 48}, DepthRange{425, 931.15});
  for (int y = 0; y < 48; ++y) {
    for (int x = 0; x < 64; ++x) EXPECT_FLOAT_EQ(r.depth.at<float>(y, x), 600.0f);
  }
  // Outside the range: 0 and surface -1.
  const DepthRender far = RenderDepth(scene, cam, {64, 48}, DepthRange{700, 931.15});
  EXPECT_EQ(far.depth.at<float>(10, 10), 0.0f);
  EXPECT_EQ(far.surface.at<int32_t>(10, 10), -1);
}

TEST(SynthRender, SevenLightingConditionsDiffer) {
  const std::vector<LightingCondition> lights = MakeLightingConditions(1);
  ASSERT_EQ(lights.size(), 7u);
  const Scene scene = MakeRandomScene(1, 1);
  io::MvsCamera cam;
  cam.K = DtuIntrinsics(80, 60);
  cam.cam_from_world = MakeRigPoses(RigOptions{})[0];
  const cv::Size size(80, 60);
  RenderOptions options;
  const std::vector<cv::Mat> images = RenderImages(scene, cam, size, lights, options);
  ASSERT_EQ(images.size(), 7u);
  for (int i = 1; i < 7; ++i) {
    EXPECT_EQ(images[i].type(), CV_8UC3);
    EXPECT_GT(cv::norm(images[i], images[0], cv::NORM_L1), 1000.0) << i;
  }
  // Deterministic regardless of the thread count.
  options.threads = 1;
  const std::vector<cv::Mat> again = RenderImages(scene, cam, size, lights, options);
  for (int i = 0; i < 7; ++i) EXPECT_EQ(cv::norm(images[i], again[i], cv::NORM_INF), 0.0);
}

TEST(SynthGroundTruth, SamplesLieOnTheSurfacesAtTheSpacing) {
  const Scene scene = MakeRandomScene(2, 1);
  const double spacing = 2.0;
  const std::vector<SurfaceSample> samples = SampleObjectSurfaces(scene, spacing);
  double area = 0;
  for (const Primitive& p : scene.primitives) area += p.Area();
  // Near-uniform: the count matches area / spacing^2 within a few percent.
  EXPECT_NEAR(samples.size() / (area / (spacing * spacing)), 1.0, 0.05);
  for (const SurfaceSample& s : samples) {
    const Primitive& p = scene.primitives[s.primitive];
    ASSERT_NEAR(p.SignedDistance(s.point), 0.0, 1e-9);
    ASSERT_NEAR(s.normal.norm(), 1.0, 1e-12);
  }
}

TEST(SynthGroundTruth, PairFileOrdersByScore) {
  Eigen::MatrixXd scores(3, 3);
  scores << 0, 1, 5, 1, 0, 2, 5, 2, 0;
  const io::PairFile pairs = MakePairFile(scores, 10);
  ASSERT_EQ(pairs.views.size(), 3u);
  ASSERT_EQ(pairs.views[0].sources.size(), 2u);
  EXPECT_EQ(pairs.views[0].sources[0].first, 2);
  EXPECT_EQ(pairs.views[0].sources[1].first, 1);
  EXPECT_EQ(pairs.views[1].sources[0].first, 2);
  EXPECT_DOUBLE_EQ(pairs.views[2].sources[0].second, 5.0);
  EXPECT_EQ(MakePairFile(scores, 1).views[0].sources.size(), 1u);
}

TEST(SynthGroundTruth, ViewScoresFavourNearbyCameras) {
  const Scene scene = MakeRandomScene(1, 1);
  RigOptions rig;
  rig.num_views = 12;
  std::vector<io::MvsCamera> cams;
  for (const Eigen::Matrix4d& E : MakeRigPoses(rig)) {
    io::MvsCamera cam;
    cam.K = DtuIntrinsics(160, 120);
    cam.cam_from_world = E;
    cams.push_back(cam);
  }
  const Eigen::MatrixXd s =
      ViewSelectionScores(scene, cams, {160, 120}, SampleObjectSurfaces(scene, 8.0));
  EXPECT_NEAR((s - s.transpose()).norm(), 0.0, 1e-9);
  EXPECT_EQ(s.diagonal().norm(), 0.0);
  // The best source of each view is among the closest few cameras.
  for (int i = 0; i < 12; ++i) {
    int best;
    s.row(i).maxCoeff(&best);
    const double d_best = (cams[i].Center() - cams[best].Center()).norm();
    int closer = 0;
    for (int j = 0; j < 12; ++j) {
      if (j != i && (cams[i].Center() - cams[j].Center()).norm() < d_best) ++closer;
    }
    EXPECT_LE(closer, 3) << "view " << i;
  }
}

TEST(SynthGroundTruth, ObsMaskContainsThePointsAndIsDilated) {
  std::vector<Eigen::Vector3f> points = {{0, 0, 0}, {10, 5, 3}, {-7.3f, 2.2f, 9.9f}};
  ObsMaskOptions options;
  options.resolution = 1.0;
  options.margin = 5.0;
  options.dilation = 2.0;
  const io::ObsMask mask = MakeObsMask(points, options);
  EXPECT_NEAR(mask.bb_min.x(), -12.3, 1e-5);
  int64_t set = 0;
  for (uint8_t m : mask.mask) set += m;
  EXPECT_LE(set, 3 * 125);
  EXPECT_GE(set, 125);
  for (const Eigen::Vector3f& p : points) {
    const int64_t x = std::lround((p.x() - mask.bb_min.x()) / mask.resolution);
    const int64_t y = std::lround((p.y() - mask.bb_min.y()) / mask.resolution);
    const int64_t z = std::lround((p.z() - mask.bb_min.z()) / mask.resolution);
    EXPECT_TRUE(mask.At(x, y, z));
    EXPECT_TRUE(mask.At(x + 2, y - 2, z + 2));  // dilated by 2 voxels
  }
  // Beyond the dilation of the first point (the others are far from it): unset.
  const int64_t x0 = std::lround(-mask.bb_min.x()), y0 = std::lround(-mask.bb_min.y()),
                z0 = std::lround(-mask.bb_min.z());
  EXPECT_TRUE(mask.At(x0, y0, z0));
  EXPECT_FALSE(mask.At(x0 + 4, y0, z0 - 4));
}

}  // namespace
}  // namespace m3vs::synth
