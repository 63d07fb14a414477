// Pinhole cameras for the synthetic scenes: DTU-like intrinsics and a DTU-like rig of cameras on
// a spherical cap looking at the objects. A camera is an io::MvsCamera (the cam.txt it is written
// as; its image size travels beside it): pixel centres are at integer coordinates (no half-pixel
// shift), extrinsics are world->camera, depth is the camera z.
#pragma once

#include <opencv2/core/types.hpp>

#include <Eigen/Core>
#include <string>
#include <vector>

#include "m3vs/io/mvsnet_cam.h"

namespace m3vs::synth {

// DTU's full-resolution (1600x1200) intrinsics (a typical DTU cam.txt).
inline constexpr double kDtuFx = 2892.33, kDtuFy = 2883.18, kDtuCx = 823.205, kDtuCy = 619.071;
inline constexpr int kDtuWidth = 1600, kDtuHeight = 1200;

// World direction through pixel (u, v) whose camera z component is 1 (so a ray parameter is a
// z-depth).
Eigen::Vector3d RayDirection(const io::MvsCamera& camera, double u, double v);
// Projects a world point: false if it is behind the camera (z <= 0). u, v may lie outside.
bool Project(
    const io::MvsCamera& camera, const Eigen::Vector3d& world, double* u, double* v, double* z);
// True if (u, v) lies inside an image of `size`: -0.5 <= u < width - 0.5 (same for v).
bool InFrame(const cv::Size& size, double u, double v);

// DTU's full-res K scaled to width x height (row 0 by width/1600, row 1 by height/1200).
Eigen::Matrix3d DtuIntrinsics(int width, int height);

struct RigOptions {
  int num_views = 49;              // cameras on the cap (DTU: 49)
  double distance = 650.0;         // camera centre to the look-at point, mm
  double cap_elevation_deg = 45;   // elevation of the cap's axis above the ground plane
  double cap_azimuth_deg = -90;    // azimuth of the cap's axis (about +z, from +x)
  double cap_half_angle_deg = 33;  // angular radius of the cap
  double look_at_height = 40.0;    // the cameras look at (0, 0, look_at_height), mm

  void Check() const;
  std::string ToString() const;
};

// world->camera poses of the rig: view 0 at the cap's centre, then a Fibonacci spiral outwards
// (neighbouring ids are neighbouring cameras), every camera looking at the look-at point with
// world +z up in the image (image +y points down towards the ground).
std::vector<Eigen::Matrix4d> MakeRigPoses(const RigOptions& options);

// A world->camera pose at `center` looking at `target` (world +z up).
Eigen::Matrix4d LookAt(const Eigen::Vector3d& center, const Eigen::Vector3d& target);

// The 640x512 training-image camera from a full-res DTU camera, as DTU's training data was made:
// x0.5 (800x600), then a centre crop to train_width x train_height
// (offset ceil((800 - w) / 2), ceil((600 - h) / 2) = (80, 44) for 640x512). No depth line.
io::MvsCamera TrainingImageCamera(const Eigen::Matrix4d& cam_from_world,
                                  int train_width,
                                  int train_height);

}  // namespace m3vs::synth
