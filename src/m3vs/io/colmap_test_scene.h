// Test helper (header only, used by colmap_model_test.cc and colmap_import_test.cc): a small
// synthetic COLMAP model with consistent projections. Cameras sit on a ring around the origin
// and look at it; random points in a cube around the origin are seen by every camera.
#pragma once

#include <Eigen/Geometry>
#include <cmath>
#include <random>
#include <vector>

#include "m3vs/io/colmap_model.h"

namespace m3vs::io::testing {

struct SyntheticColmapScene {
  ColmapModel model;
  std::vector<uint32_t> image_ids;  // ascending
  double fx = 0, fy = 0, cx = 0, cy = 0;
};

// R (cam_from_world) of a camera at `center` looking at `target`, +y roughly world -z ("down").
inline Eigen::Matrix3d LookAt(const Eigen::Vector3d& center, const Eigen::Vector3d& target) {
  const Eigen::Vector3d z = (target - center).normalized();
  Eigen::Vector3d x = z.cross(Eigen::Vector3d(0, 0, -1));
  if (x.norm() < 1e-6) x = z.cross(Eigen::Vector3d(0, 1, 0));
  x.normalize();
  const Eigen::Vector3d y = z.cross(x);
  Eigen::Matrix3d R;
  R.row(0) = x;
  R.row(1) = y;
  R.row(2) = z;
  return R;
}

// `num_images` images with ids 3, 7, 11, ... (non-contiguous, in reverse ring order); one
// PINHOLE camera per image; `num_points` points; every image also has one untriangulated point.
inline SyntheticColmapScene MakeSyntheticColmapScene(int num_images,
                                                     int num_points,
                                                     unsigned seed = 1) {
  std::mt19937 rng(seed);
  std::uniform_real_distribution<double> unit(-1.0, 1.0);
  SyntheticColmapScene scene;
  scene.fx = 300.0, scene.fy = 310.0, scene.cx = 160.5, scene.cy = 120.25;
  const int width = 320, height = 240;
  std::vector<Eigen::Vector3d> points(num_points);
  for (auto& p : points) p = Eigen::Vector3d(unit(rng), unit(rng), unit(rng));
  for (int i = 0; i < num_images; ++i) {
    const uint32_t image_id = 3 + 4 * static_cast<uint32_t>(num_images - 1 - i);
    const double angle = 0.25 * i;  // ~14 degrees apart
    const Eigen::Vector3d center(6.0 * std::cos(angle), 6.0 * std::sin(angle), 1.0 + 0.1 * i);
    const Eigen::Matrix3d R = LookAt(center, Eigen::Vector3d::Zero());
    const Eigen::Vector3d t = -R * center;
    const Eigen::Quaterniond q(R);
    ColmapCamera cam;
    cam.camera_id = 100 + image_id;
    cam.model_id = static_cast<int>(ColmapCameraModel::kPinhole);
    cam.width = width;
    cam.height = height;
    cam.params = {scene.fx, scene.fy, scene.cx, scene.cy};
    scene.model.cameras[cam.camera_id] = cam;
    ColmapImage im;
    im.image_id = image_id;
    im.qvec = {q.w(), q.x(), q.y(), q.z()};
    im.tvec = {t.x(), t.y(), t.z()};
    im.camera_id = cam.camera_id;
    im.name = "img_" + std::to_string(image_id) + ".png";
    im.points2d.push_back({5.5, 7.25, -1});
    scene.model.images[image_id] = im;
  }
  for (const auto& [image_id, unused] : scene.model.images) scene.image_ids.push_back(image_id);
  for (int j = 0; j < num_points; ++j) {
    ColmapPoint3D pt;
    pt.point3d_id = 1000 + 3 * static_cast<uint64_t>(j);
    pt.xyz = points[j];
    pt.rgb = {static_cast<uint8_t>(j), 128, static_cast<uint8_t>(255 - j)};
    pt.error = 0.5 + 0.01 * j;
    for (auto& [image_id, im] : scene.model.images) {
      const Eigen::Vector3d X =
          im.Rotation() * points[j] + Eigen::Vector3d(im.tvec[0], im.tvec[1], im.tvec[2]);
      const double u = scene.fx * X.x() / X.z() + scene.cx;
      const double v = scene.fy * X.y() / X.z() + scene.cy;
      pt.track.push_back({image_id, static_cast<uint32_t>(im.points2d.size())});
      im.points2d.push_back({u + 0.5, v + 0.5, static_cast<int64_t>(pt.point3d_id)});
    }
    scene.model.points3d[pt.point3d_id] = pt;
  }
  return scene;
}

}  // namespace m3vs::io::testing
