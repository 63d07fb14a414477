#include "m3vs/synth/rig.h"

#include <Eigen/Geometry>
#include <Eigen/LU>
#include <cmath>
#include <sstream>

#include "m3vs/util/errors.h"

namespace m3vs::synth {
namespace {
constexpr double kPi = 3.14159265358979323846;
double Rad(double deg) { return deg * kPi / 180.0; }
}  // namespace

Eigen::Vector3d RayDirection(const io::MvsCamera& camera, double u, double v) {
  const Eigen::Vector3d pix(u, v, 1.0);
  Eigen::Vector3d cam = camera.K.inverse() * pix;
  cam /= cam.z();
  const Eigen::Matrix3d R = camera.cam_from_world.topLeftCorner<3, 3>();
  return R.transpose() * cam;
}

bool Project(
    const io::MvsCamera& camera, const Eigen::Vector3d& world, double* u, double* v, double* z) {
  const Eigen::Matrix3d R = camera.cam_from_world.topLeftCorner<3, 3>();
  const Eigen::Vector3d t = camera.cam_from_world.topRightCorner<3, 1>();
  const Eigen::Vector3d cam = R * world + t;
  *z = cam.z();
  if (cam.z() <= 0) return false;
  const Eigen::Vector3d pix = camera.K * cam;
  *u = pix.x() / pix.z();
  *v = pix.y() / pix.z();
  return true;
}

bool InFrame(const cv::Size& size, double u, double v) {
  return u >= -0.5 && u < size.width - 0.5 && v >= -0.5 && v < size.height - 0.5;
}

Eigen::Matrix3d DtuIntrinsics(int width, int height) {
  const double sx = static_cast<double>(width) / kDtuWidth;
  const double sy = static_cast<double>(height) / kDtuHeight;
  Eigen::Matrix3d K = Eigen::Matrix3d::Identity();
  K(0, 0) = kDtuFx * sx;
  K(0, 2) = kDtuCx * sx;
  K(1, 1) = kDtuFy * sy;
  K(1, 2) = kDtuCy * sy;
  return K;
}

void RigOptions::Check() const {
  CheckArg(num_views >= 2 && num_views <= 1000, "rig: num_views must be in [2, 1000]");
  CheckArg(distance >= 300 && distance <= 2000, "rig: distance must be in [300, 2000] mm");
  CheckArg(cap_half_angle_deg > 0 && cap_half_angle_deg < 80, "rig: cap half angle in (0, 80)");
  CheckArg(
      cap_elevation_deg - cap_half_angle_deg > 2 && cap_elevation_deg + cap_half_angle_deg < 88,
      "rig: the cap must stay between 2 and 88 degrees of elevation");
}

std::string RigOptions::ToString() const {
  std::ostringstream s;
  s << "views=" << num_views << " distance=" << distance << "mm cap(elevation=" << cap_elevation_deg
    << " azimuth=" << cap_azimuth_deg << " half_angle=" << cap_half_angle_deg
    << ") look_at_height=" << look_at_height;
  return s.str();
}

Eigen::Matrix4d LookAt(const Eigen::Vector3d& center, const Eigen::Vector3d& target) {
  const Eigen::Vector3d z = (target - center).normalized();
  const Eigen::Vector3d x = z.cross(Eigen::Vector3d::UnitZ()).normalized();
  const Eigen::Vector3d y = z.cross(x);
  Eigen::Matrix3d R;
  R.row(0) = x.transpose();
  R.row(1) = y.transpose();
  R.row(2) = z.transpose();
  Eigen::Matrix4d E = Eigen::Matrix4d::Identity();
  E.topLeftCorner<3, 3>() = R;
  E.topRightCorner<3, 1>() = -R * center;
  return E;
}

std::vector<Eigen::Matrix4d> MakeRigPoses(const RigOptions& options) {
  options.Check();
  const Eigen::Vector3d target(0, 0, options.look_at_height);
  const double el = Rad(options.cap_elevation_deg), az = Rad(options.cap_azimuth_deg);
  const Eigen::Vector3d axis(
      std::cos(el) * std::cos(az), std::cos(el) * std::sin(az), std::sin(el));
  const Eigen::Vector3d e1 = Eigen::Vector3d::UnitZ().cross(axis).normalized();
  const Eigen::Vector3d e2 = axis.cross(e1);
  const double cos_cap = std::cos(Rad(options.cap_half_angle_deg));
  const double golden = kPi * (3.0 - std::sqrt(5.0));
  std::vector<Eigen::Matrix4d> poses;
  const int n = options.num_views;
  for (int i = 0; i < n; ++i) {
    // Equal-area spiral: cos(theta) uniform in [cos_cap, 1]; view 0 near the axis.
    const double cos_t = 1.0 - (1.0 - cos_cap) * (i + 0.5) / n;
    const double sin_t = std::sqrt(std::max(0.0, 1.0 - cos_t * cos_t));
    const double phi = i * golden;
    const Eigen::Vector3d dir = cos_t * axis + sin_t * (std::cos(phi) * e1 + std::sin(phi) * e2);
    poses.push_back(LookAt(target + options.distance * dir, target));
  }
  return poses;
}

io::MvsCamera TrainingImageCamera(const Eigen::Matrix4d& cam_from_world,
                                  int train_width,
                                  int train_height) {
  io::MvsCamera full;
  full.K = DtuIntrinsics(kDtuWidth, kDtuHeight);
  full.cam_from_world = cam_from_world;
  const int half_width = kDtuWidth / 2, half_height = kDtuHeight / 2;
  const int x0 = (half_width - train_width + 1) / 2, y0 = (half_height - train_height + 1) / 2;
  return full.Scaled(0.5, 0.5).Cropped(x0, y0);
}

}  // namespace m3vs::synth
