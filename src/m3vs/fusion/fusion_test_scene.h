// An analytic test scene for fusion tests and benchmarks (header-only, not part of the library
// API): a sphere in front of a square background plane, seen by look-at cameras. Depth maps,
// normals and images are computed exactly per pixel.
#pragma once

#include <opencv2/core/mat.hpp>

#include <Eigen/Geometry>
#include <algorithm>
#include <cmath>
#include <limits>
#include <vector>

#include "m3vs/fusion/depth_fusion.h"
#include "m3vs/io/mvsnet_cam.h"

namespace m3vs::fusion::testing {

struct AnalyticScene {
  Eigen::Vector3d sphere_center = Eigen::Vector3d(0, 0, 0);
  double sphere_radius = 1.0;
  double plane_z = 1.5;     // background plane z = plane_z ...
  double plane_half = 2.5;  // ... restricted to |x|, |y| <= plane_half

  // z-depth s of the first hit of X = c + s * w (w = R^T K^-1 [u v 1], so s is the camera
  // z-depth), or 0 if the ray misses. *normal receives the world normal at the hit.
  double Hit(const Eigen::Vector3d& c, const Eigen::Vector3d& w, Eigen::Vector3d* normal) const {
    double best = std::numeric_limits<double>::infinity();
    const Eigen::Vector3d oc = c - sphere_center;
    const double a = w.squaredNorm(), b = 2 * oc.dot(w),
                 cc = oc.squaredNorm() - sphere_radius * sphere_radius;
    const double disc = b * b - 4 * a * cc;
    if (disc >= 0) {
      const double s = (-b - std::sqrt(disc)) / (2 * a);
      if (s > 0) {
        best = s;
        *normal = (c + s * w - sphere_center).normalized();
      }
    }
    if (std::fabs(w.z()) > 1e-12) {
      const double s = (plane_z - c.z()) / w.z();
      const Eigen::Vector3d x = c + s * w;
      if (s > 0 && s < best && std::fabs(x.x()) <= plane_half && std::fabs(x.y()) <= plane_half) {
        best = s;
        *normal = Eigen::Vector3d(0, 0, -1);
      }
    }
    return std::isfinite(best) ? best : 0.0;
  }

  // Distance from x to the scene surface (sphere or plane patch).
  double Distance(const Eigen::Vector3d& x) const {
    const double ds = std::fabs((x - sphere_center).norm() - sphere_radius);
    const double dx = std::max(0.0, std::fabs(x.x()) - plane_half);
    const double dy = std::max(0.0, std::fabs(x.y()) - plane_half);
    const double dp = std::sqrt(dx * dx + dy * dy + (x.z() - plane_z) * (x.z() - plane_z));
    return std::min(ds, dp);
  }
};

// A camera at `center` looking at `target`, image x right and y down (camera y close to world +y).
inline io::MvsCamera LookAtCamera(
    const Eigen::Vector3d& center, const Eigen::Vector3d& target, double f, double cx, double cy) {
  const Eigen::Vector3d z = (target - center).normalized();
  Eigen::Vector3d down(0, 1, 0);
  if (std::fabs(z.dot(down)) > 0.99) down = Eigen::Vector3d(0, 0, 1);
  const Eigen::Vector3d x = down.cross(z).normalized();
  const Eigen::Vector3d y = z.cross(x);
  Eigen::Matrix3d r;
  r.row(0) = x.transpose();
  r.row(1) = y.transpose();
  r.row(2) = z.transpose();
  io::MvsCamera cam;
  cam.cam_from_world.setIdentity();
  cam.cam_from_world.topLeftCorner<3, 3>() = r;
  cam.cam_from_world.topRightCorner<3, 1>() = -r * center;
  cam.K << f, 0, cx, 0, f, cy, 0, 0, 1;
  cam.depth_min = 1.0;
  cam.depth_interval = 0.01;
  return cam;
}

// Renders one view: exact depth (and normal map, camera frame) at `depth_size`, with K given at
// `image_size` and scaled by depth/image width (the image is a coordinate pattern:
// R = x mod 256, G = y mod 256, B = 77).
inline FusionView RenderView(const AnalyticScene& scene,
                             const io::MvsCamera& camera,
                             int id,
                             const cv::Size& image_size,
                             const cv::Size& depth_size,
                             bool with_normals,
                             bool with_image) {
  FusionView v;
  v.id = id;
  v.camera = camera;
  v.image_size = image_size;
  const double s = static_cast<double>(depth_size.width) / image_size.width;
  Eigen::Matrix3d k = camera.K;
  k.row(0) *= s;
  k.row(1) *= s;
  const Eigen::Matrix3d r = camera.cam_from_world.topLeftCorner<3, 3>();
  const Eigen::Vector3d c = -r.transpose() * camera.cam_from_world.topRightCorner<3, 1>();
  const Eigen::Matrix3d w_from_pixel = r.transpose() * k.inverse();
  v.depth.create(depth_size, CV_32FC1);
  v.confidence = cv::Mat(depth_size, CV_32FC1, cv::Scalar(1.0f));
  if (with_normals) v.normal.create(depth_size, CV_32FC3);
  for (int y = 0; y < depth_size.height; ++y) {
    for (int x = 0; x < depth_size.width; ++x) {
      Eigen::Vector3d n(0, 0, 0);
      const double d = scene.Hit(c, w_from_pixel * Eigen::Vector3d(x, y, 1), &n);
      v.depth.at<float>(y, x) = static_cast<float>(d);
      if (with_normals) {
        const Eigen::Vector3d nc = r * n;
        v.normal.at<cv::Vec3f>(y, x) = cv::Vec3f(nc.x(), nc.y(), nc.z());
      }
    }
  }
  if (with_image) {
    v.image.create(image_size, CV_8UC3);
    for (int y = 0; y < image_size.height; ++y)
      for (int x = 0; x < image_size.width; ++x)
        v.image.at<cv::Vec3b>(y, x) = cv::Vec3b(x % 256, y % 256, 77);
  }
  return v;
}

// Cameras on a grid of `rows` x `cols` positions on a cap at `distance` in front of the scene
// (looking at the origin along +z).
inline std::vector<io::MvsCamera> CapCameras(
    int rows, int cols, double distance, double spread, double f, double cx, double cy) {
  std::vector<io::MvsCamera> cams;
  for (int i = 0; i < rows; ++i) {
    for (int j = 0; j < cols; ++j) {
      const double ax = rows > 1 ? spread * (2.0 * i / (rows - 1) - 1.0) : 0.0;
      const double ay = cols > 1 ? spread * (2.0 * j / (cols - 1) - 1.0) : 0.0;
      const Eigen::Vector3d center(distance * std::sin(ay),
                                   distance * std::sin(ax),
                                   -distance * std::cos(ax) * std::cos(ay));
      cams.push_back(LookAtCamera(center, Eigen::Vector3d::Zero(), f, cx, cy));
    }
  }
  return cams;
}

// pair.txt where each view's sources are the `num_sources` nearest camera centres.
inline io::PairFile NearestPairs(const std::vector<io::MvsCamera>& cams, int num_sources) {
  io::PairFile pairs;
  for (size_t i = 0; i < cams.size(); ++i) {
    const Eigen::Matrix3d ri = cams[i].cam_from_world.topLeftCorner<3, 3>();
    const Eigen::Vector3d ci = -ri.transpose() * cams[i].cam_from_world.topRightCorner<3, 1>();
    std::vector<std::pair<double, int>> by_dist;
    for (size_t j = 0; j < cams.size(); ++j) {
      if (j == i) continue;
      const Eigen::Matrix3d rj = cams[j].cam_from_world.topLeftCorner<3, 3>();
      const Eigen::Vector3d cj = -rj.transpose() * cams[j].cam_from_world.topRightCorner<3, 1>();
      by_dist.emplace_back((ci - cj).norm(), static_cast<int>(j));
    }
    std::sort(by_dist.begin(), by_dist.end());
    io::ViewPair vp;
    vp.ref_id = static_cast<int>(i);
    for (int k = 0; k < num_sources && k < static_cast<int>(by_dist.size()); ++k)
      vp.sources.emplace_back(by_dist[k].second, 100.0 - k);
    pairs.views.push_back(vp);
  }
  return pairs;
}

}  // namespace m3vs::fusion::testing
