#include "m3vs/synth/ground_truth.h"

#include <algorithm>
#include <cmath>
#include <numeric>

#include "m3vs/util/errors.h"
#include "m3vs/util/parallel.h"

namespace m3vs::synth {
namespace {

constexpr double kPi = 3.14159265358979323846;

int Count(double length, double spacing, int minimum = 1) {
  return std::max(minimum, static_cast<int>(std::lround(length / spacing)));
}

void SampleSphere(const Primitive& p, int index, double s, std::vector<SurfaceSample>* out) {
  const int rings = Count(kPi * p.radius, s);
  for (int i = 0; i < rings; ++i) {
    const double theta = (i + 0.5) * kPi / rings;
    const int n = Count(2 * kPi * p.radius * std::sin(theta), s);
    for (int j = 0; j < n; ++j) {
      const double phi = (j + 0.5 * (i % 2)) * 2 * kPi / n;
      const Eigen::Vector3d dir(
          std::sin(theta) * std::cos(phi), std::sin(theta) * std::sin(phi), std::cos(theta));
      out->push_back({p.center + p.radius * dir, dir, index});
    }
  }
}

void SampleBox(const Primitive& p, int index, double s, std::vector<SurfaceSample>* out) {
  const double cs = p.cos_yaw(), sn = p.sin_yaw();
  auto to_world = [&](const Eigen::Vector3d& l) {
    return Eigen::Vector3d(cs * l.x() - sn * l.y(), sn * l.x() + cs * l.y(), l.z());
  };
  for (int axis = 0; axis < 3; ++axis) {
    const int b = (axis + 1) % 3, c = (axis + 2) % 3;
    const int nb = Count(2 * p.half_size[b], s), nc = Count(2 * p.half_size[c], s);
    for (int sign = 1; sign >= -1; sign -= 2) {
      Eigen::Vector3d ln = Eigen::Vector3d::Zero();
      ln[axis] = sign;
      const Eigen::Vector3d normal = to_world(ln);
      for (int i = 0; i < nb; ++i) {
        for (int j = 0; j < nc; ++j) {
          Eigen::Vector3d l;
          l[axis] = sign * p.half_size[axis];
          l[b] = -p.half_size[b] + (i + 0.5) * 2 * p.half_size[b] / nb;
          l[c] = -p.half_size[c] + (j + 0.5) * 2 * p.half_size[c] / nc;
          out->push_back({p.center + to_world(l), normal, index});
        }
      }
    }
  }
}

void SampleCylinder(const Primitive& p, int index, double s, std::vector<SurfaceSample>* out) {
  const int n_phi = Count(2 * kPi * p.radius, s, 3), n_z = Count(p.height, s);
  for (int k = 0; k < n_z; ++k) {
    const double z = p.center.z() + (k + 0.5) * p.height / n_z;
    for (int j = 0; j < n_phi; ++j) {
      const double phi = (j + 0.5 * (k % 2)) * 2 * kPi / n_phi;
      const Eigen::Vector3d n(std::cos(phi), std::sin(phi), 0);
      out->push_back(
          {Eigen::Vector3d(p.center.x() + p.radius * n.x(), p.center.y() + p.radius * n.y(), z),
           n,
           index});
    }
  }
  const int n_r = Count(p.radius, s);
  for (int cap = 0; cap < 2; ++cap) {
    const double z = cap == 0 ? p.center.z() + p.height : p.center.z();
    const Eigen::Vector3d normal(0, 0, cap == 0 ? 1.0 : -1.0);
    for (int i = 0; i < n_r; ++i) {
      const double rho = (i + 0.5) * p.radius / n_r;
      const int n = Count(2 * kPi * rho, s);
      for (int j = 0; j < n; ++j) {
        const double phi = (j + 0.5 * (i % 2)) * 2 * kPi / n;
        out->push_back(
            {Eigen::Vector3d(
                 p.center.x() + rho * std::cos(phi), p.center.y() + rho * std::sin(phi), z),
             normal,
             index});
      }
    }
  }
}

// Visibility of every sample in every camera: vis[i * N + c].
std::vector<uint8_t> VisibilityTable(const Scene& scene,
                                     const std::vector<io::MvsCamera>& cameras,
                                     const cv::Size& size,
                                     const std::vector<SurfaceSample>& samples,
                                     int threads) {
  const size_t n = cameras.size();
  std::vector<uint8_t> vis(samples.size() * n, 0);
  ParallelForDynamic(static_cast<int64_t>(samples.size()), threads, [&](int64_t i) {
    for (size_t c = 0; c < n; ++c) vis[i * n + c] = IsVisible(scene, cameras[c], size, samples[i]);
  });
  return vis;
}

}  // namespace

std::vector<SurfaceSample> SampleObjectSurfaces(const Scene& scene, double spacing) {
  CheckArg(spacing > 0, "synth: surface sample spacing must be positive");
  std::vector<SurfaceSample> out;
  for (size_t i = 0; i < scene.primitives.size(); ++i) {
    const Primitive& p = scene.primitives[i];
    const int index = static_cast<int>(i);
    switch (p.type) {
      case PrimitiveType::kSphere:
        SampleSphere(p, index, spacing, &out);
        break;
      case PrimitiveType::kBox:
        SampleBox(p, index, spacing, &out);
        break;
      case PrimitiveType::kCylinder:
        SampleCylinder(p, index, spacing, &out);
        break;
      default:
        break;
    }
  }
  return out;
}

bool IsVisible(const Scene& scene,
               const io::MvsCamera& camera,
               const cv::Size& size,
               const SurfaceSample& sample) {
  const Eigen::Vector3d center = camera.Center();
  const Eigen::Vector3d to_camera = center - sample.point;
  if (to_camera.dot(sample.normal) <= 0) return false;
  double u, v, z;
  if (!Project(camera, sample.point, &u, &v, &z) || !InFrame(size, u, v)) return false;
  // The sample itself lies at parameter 1 of this segment.
  return !scene.Occluded(center, sample.point - center, 1.0 - 1e-7);
}

std::vector<SurfaceSample> KeepVisible(const Scene& scene,
                                       const std::vector<io::MvsCamera>& cameras,
                                       const cv::Size& size,
                                       const std::vector<SurfaceSample>& samples,
                                       int threads) {
  std::vector<uint8_t> keep(samples.size(), 0);
  ParallelForDynamic(static_cast<int64_t>(samples.size()), threads, [&](int64_t i) {
    for (const io::MvsCamera& camera : cameras) {
      if (IsVisible(scene, camera, size, samples[i])) {
        keep[i] = 1;
        break;
      }
    }
  });
  std::vector<SurfaceSample> out;
  for (size_t i = 0; i < samples.size(); ++i) {
    if (keep[i]) out.push_back(samples[i]);
  }
  return out;
}

Eigen::MatrixXd ViewSelectionScores(const Scene& scene,
                                    const std::vector<io::MvsCamera>& cameras,
                                    const cv::Size& size,
                                    const std::vector<SurfaceSample>& samples,
                                    int threads) {
  const int n = static_cast<int>(cameras.size());
  const std::vector<uint8_t> vis = VisibilityTable(scene, cameras, size, samples, threads);
  std::vector<Eigen::Vector3d> centers;
  for (const io::MvsCamera& c : cameras) centers.push_back(c.Center());
  Eigen::MatrixXd scores = Eigen::MatrixXd::Zero(n, n);
  constexpr double kTheta0 = 5.0, kSigma1 = 1.0, kSigma2 = 10.0;
  ParallelForDynamic(n, threads, [&](int64_t i) {
    for (size_t k = 0; k < samples.size(); ++k) {
      if (!vis[k * n + i]) continue;
      const Eigen::Vector3d a = centers[i] - samples[k].point;
      for (int j = 0; j < n; ++j) {
        if (j == i || !vis[k * n + j]) continue;
        const Eigen::Vector3d b = centers[j] - samples[k].point;
        const double cosine = std::clamp(a.dot(b) / (a.norm() * b.norm()), -1.0, 1.0);
        const double theta = std::acos(cosine) * 180.0 / kPi;
        const double sigma = theta <= kTheta0 ? kSigma1 : kSigma2;
        scores(i, j) += std::exp(-(theta - kTheta0) * (theta - kTheta0) / (2 * sigma * sigma));
      }
    }
  });
  return scores;
}

io::PairFile MakePairFile(const Eigen::MatrixXd& scores, int num_sources) {
  io::PairFile pairs;
  const int n = static_cast<int>(scores.rows());
  for (int i = 0; i < n; ++i) {
    std::vector<int> order;
    for (int j = 0; j < n; ++j) {
      if (j != i) order.push_back(j);
    }
    std::stable_sort(
        order.begin(), order.end(), [&](int a, int b) { return scores(i, a) > scores(i, b); });
    if (static_cast<int>(order.size()) > num_sources) order.resize(num_sources);
    io::ViewPair view;
    view.ref_id = i;
    for (int j : order) view.sources.emplace_back(j, scores(i, j));
    pairs.views.push_back(view);
  }
  return pairs;
}

io::ObsMask MakeObsMask(const std::vector<Eigen::Vector3f>& points, const ObsMaskOptions& options) {
  CheckArg(!points.empty(), "synth: ObsMask needs at least one point");
  CheckArg(options.resolution > 0 && options.margin >= 0 && options.dilation >= 0,
           "synth: ObsMask resolution must be positive, margin and dilation non-negative");
  Eigen::Vector3d lo = points[0].cast<double>(), hi = lo;
  for (const Eigen::Vector3f& p : points) {
    lo = lo.cwiseMin(p.cast<double>());
    hi = hi.cwiseMax(p.cast<double>());
  }
  io::ObsMask mask;
  mask.resolution = options.resolution;
  mask.bb_min = lo - Eigen::Vector3d::Constant(options.margin);
  mask.bb_max = hi + Eigen::Vector3d::Constant(options.margin);
  for (int k = 0; k < 3; ++k) {
    mask.dims[k] =
        static_cast<int64_t>(std::floor((mask.bb_max[k] - mask.bb_min[k]) / mask.resolution)) + 1;
  }
  const int64_t X = mask.dims[0], Y = mask.dims[1], Z = mask.dims[2];
  CheckArg(X * Y * Z <= int64_t{1} << 31, "synth: ObsMask grid too large; raise the resolution");
  mask.mask.assign(static_cast<size_t>(X * Y * Z), 0);
  for (const Eigen::Vector3f& p : points) {
    int64_t idx[3];
    bool inside = true;
    for (int k = 0; k < 3; ++k) {
      idx[k] = static_cast<int64_t>(std::round((p[k] - mask.bb_min[k]) / mask.resolution));
      inside = inside && idx[k] >= 0 && idx[k] < mask.dims[k];
    }
    if (inside) mask.mask[idx[0] + X * (idx[1] + Y * idx[2])] = 1;
  }
  // Separable (cube) dilation by r voxels along x, y, z.
  const int64_t r = static_cast<int64_t>(std::floor(options.dilation / options.resolution));
  if (r > 0) {
    const int64_t strides[3] = {1, X, X * Y};
    for (int axis = 0; axis < 3; ++axis) {
      std::vector<uint8_t> src = mask.mask;
      const int64_t len = mask.dims[axis], stride = strides[axis];
      for (int64_t base = 0; base < X * Y * Z; ++base) {
        const int64_t coord = (base / stride) % len;
        if (!src[base]) continue;
        for (int64_t d = std::max<int64_t>(0, coord - r); d <= std::min(len - 1, coord + r); ++d) {
          mask.mask[base + (d - coord) * stride] = 1;
        }
      }
    }
  }
  return mask;
}

Eigen::Vector4d GroundPlane(const Scene& scene) {
  double z = 0.0;
  for (const Primitive& p : scene.primitives) {
    if (p.type == PrimitiveType::kGround) z = p.center.z();
  }
  return Eigen::Vector4d(0, 0, 1, -z);
}

}  // namespace m3vs::synth
