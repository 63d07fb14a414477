#include "m3vs/io/colmap_import.h"

#include <algorithm>
#include <cctype>
#include <cmath>
#include <cstdio>
#include <map>
#include <numeric>
#include <ostream>
#include <set>
#include <sstream>

#include "m3vs/io/image.h"
#include "m3vs/io/layout.h"
#include "m3vs/util/errors.h"
#include "m3vs/util/file_utils.h"
#include "m3vs/util/progress.h"

namespace m3vs::io {
namespace fs = std::filesystem;

void ColmapImportOptions::Check() const {
  CheckArg(depth_quantile_low >= 0.0 && depth_quantile_low < depth_quantile_high &&
               depth_quantile_high <= 1.0,
           "ColmapImportOptions: need 0 <= depth_quantile_low < depth_quantile_high <= 1");
  CheckArg(depth_num == 0 || depth_num >= 2, "ColmapImportOptions: depth_num must be 0 or >= 2");
  CheckArg(interval_scale > 0.0, "ColmapImportOptions: interval_scale must be > 0");
  CheckArg(sigma1 > 0.0 && sigma2 > 0.0, "ColmapImportOptions: sigma1 and sigma2 must be > 0");
  CheckArg(theta0 >= 0.0 && theta0 <= 180.0, "ColmapImportOptions: theta0 must be in [0, 180]");
  CheckArg(num_sources >= 1, "ColmapImportOptions: num_sources must be >= 1");
}

std::string ColmapImportOptions::ToString() const {
  std::ostringstream ss;
  ss << "ColmapImportOptions{depth_quantile_low=" << depth_quantile_low
     << ", depth_quantile_high=" << depth_quantile_high << ", depth_num=" << depth_num
     << (depth_num == 0 ? " (inverse-depth rule)" : "") << ", interval_scale=" << interval_scale
     << ", theta0=" << theta0 << ", sigma1=" << sigma1 << ", sigma2=" << sigma2
     << ", num_sources=" << num_sources << ", write_images=" << write_images << "}";
  return ss.str();
}

double ViewSelectionScore(const Eigen::Vector3d& point,
                          const Eigen::Vector3d& ci,
                          const Eigen::Vector3d& cj,
                          const ColmapImportOptions& options) {
  const Eigen::Vector3d a = ci - point, b = cj - point;
  const double denom = a.norm() * b.norm();
  if (denom <= 0.0) return 0.0;
  const double cos_theta = std::clamp(a.dot(b) / denom, -1.0, 1.0);
  const double theta = std::acos(cos_theta) * 180.0 / M_PI;
  const double sigma = theta <= options.theta0 ? options.sigma1 : options.sigma2;
  const double d = theta - options.theta0;
  return std::exp(-d * d / (2.0 * sigma * sigma));
}

namespace {

std::string NotPinholeMessage(const ColmapCamera& cam) {
  return "COLMAP camera " + std::to_string(cam.camera_id) + " has model " +
         ColmapModelName(cam.model_id) +
         "; m3vs imports only undistorted SIMPLE_PINHOLE/PINHOLE models. Run `colmap "
         "image_undistorter --image_path IMAGES --input_path SPARSE --output_path DENSE` first "
         "and import DENSE/sparse with DENSE/images.";
}

Eigen::Matrix3d PinholeK(const ColmapCamera& cam) {
  Eigen::Matrix3d K = Eigen::Matrix3d::Identity();
  const auto& p = cam.params;
  if (cam.model() == ColmapCameraModel::kSimplePinhole) {
    K(0, 0) = K(1, 1) = p[0];
    K(0, 2) = p[1];
    K(1, 2) = p[2];
  } else {
    K(0, 0) = p[0];
    K(1, 1) = p[1];
    K(0, 2) = p[2];
    K(1, 2) = p[3];
  }
  return K;
}

}  // namespace

ColmapConversion ConvertColmapModel(const ColmapModel& model, const ColmapImportOptions& options) {
  options.Check();
  ColmapConversion out;
  const int n = static_cast<int>(model.images.size());
  if (n == 0) throw DataError("COLMAP model has no images");
  std::map<uint32_t, int> index_of;
  std::vector<const ColmapImage*> images;
  for (const auto& [id, im] : model.images) {  // std::map: ascending image id
    index_of[id] = static_cast<int>(images.size());
    images.push_back(&im);
    out.image_ids.push_back(id);
    out.names.push_back(im.name);
  }
  // Cameras: E, K; and the centres for view selection.
  std::vector<Eigen::Vector3d> centers(n);
  for (int i = 0; i < n; ++i) {
    const ColmapImage& im = *images[i];
    const auto cam_it = model.cameras.find(im.camera_id);
    if (cam_it == model.cameras.end()) {
      throw DataError("COLMAP image " + std::to_string(im.image_id) + " (" + im.name +
                      ") refers to camera " + std::to_string(im.camera_id) +
                      ", which is not in cameras");
    }
    const ColmapCamera& cam = cam_it->second;
    if (cam.model() != ColmapCameraModel::kSimplePinhole &&
        cam.model() != ColmapCameraModel::kPinhole) {
      throw DataError(NotPinholeMessage(cam));
    }
    MvsCamera mvs;
    mvs.cam_from_world = im.CamFromWorld();
    mvs.K = PinholeK(cam);
    out.cameras.push_back(mvs);
    centers[i] = im.Center();
  }
  // Observed points per image (unique, triangulated, existing).
  std::vector<std::vector<uint64_t>> observed(n);
  for (int i = 0; i < n; ++i) {
    std::set<uint64_t> ids;
    for (const ColmapPoint2D& p : images[i]->points2d) {
      if (p.point3d_id >= 0 && model.points3d.count(static_cast<uint64_t>(p.point3d_id))) {
        ids.insert(static_cast<uint64_t>(p.point3d_id));
      }
    }
    observed[i].assign(ids.begin(), ids.end());
  }
  // Depth range, number and interval.
  for (int i = 0; i < n; ++i) {
    MvsCamera& mvs = out.cameras[i];
    std::vector<double> z;
    for (uint64_t id : observed[i]) {
      const Eigen::Vector3d& X = model.points3d.at(id).xyz;
      const double depth =
          (mvs.cam_from_world.topLeftCorner<3, 3>() * X + mvs.cam_from_world.topRightCorner<3, 1>())
              .z();
      if (depth > 0.0) z.push_back(depth);
    }
    out.num_points.push_back(static_cast<int>(z.size()));
    const std::string what =
        "COLMAP image " + std::to_string(images[i]->image_id) + " (" + images[i]->name + "): ";
    if (z.empty())
      throw DataError(what + "no observed 3D point in front of the camera, so no depth range");
    std::sort(z.begin(), z.end());
    const size_t count = z.size();
    const auto at = [&](double q) {
      return z[std::min(count - 1, static_cast<size_t>(q * static_cast<double>(count)))];
    };
    const double dmin = at(options.depth_quantile_low);
    const double dmax = at(options.depth_quantile_high);
    if (!(dmax > dmin)) {
      throw DataError(what + "degenerate depth range [" + std::to_string(dmin) + ", " +
                      std::to_string(dmax) + "] from " + std::to_string(count) + " points");
    }
    double num = options.depth_num;
    if (options.depth_num == 0) {
      const double dist = dmin / mvs.K(0, 0);  // |P(cx+1, cy) - P(cx, cy)| at depth dmin
      num = (1.0 / dmin - 1.0 / dmax) / (1.0 / dmin - 1.0 / (dmin + dist));
      if (!(num > 1.0)) num = 2.0;  // a range thinner than one pixel of disparity
    }
    mvs.depth_min = dmin;
    mvs.depth_interval = (dmax - dmin) / (num - 1.0) / options.interval_scale;
    mvs.depth_num = num;
    mvs.depth_max = dmax;
  }
  // View selection: accumulate over each point's images (unique per point).
  std::vector<double> score(static_cast<size_t>(n) * n, 0.0);
  for (const auto& [id, pt] : model.points3d) {
    std::set<int> views;
    for (const ColmapTrackElement& e : pt.track) {
      const auto it = index_of.find(e.image_id);
      if (it == index_of.end()) continue;
      // Count the point only for images that observe it (consistent with `observed`).
      if (std::binary_search(observed[it->second].begin(), observed[it->second].end(), id)) {
        views.insert(it->second);
      }
    }
    for (auto a = views.begin(); a != views.end(); ++a) {
      for (auto b = std::next(a); b != views.end(); ++b) {
        const double s = ViewSelectionScore(pt.xyz, centers[*a], centers[*b], options);
        score[*a * n + *b] += s;
        score[*b * n + *a] += s;
      }
    }
  }
  for (int i = 0; i < n; ++i) {
    std::vector<int> order;
    for (int j = 0; j < n; ++j) {
      if (j != i) order.push_back(j);
    }
    std::stable_sort(order.begin(), order.end(), [&](int a, int b) {
      return score[i * n + a] > score[i * n + b];
    });
    order.resize(std::min<size_t>(order.size(), options.num_sources));
    ViewPair view;
    view.ref_id = i;
    for (int j : order) view.sources.emplace_back(j, score[i * n + j]);
    out.pairs.views.push_back(view);
  }
  return out;
}

ColmapImportResult ImportColmap(const fs::path& model_dir,
                                const fs::path& images_dir,
                                const fs::path& out_dir,
                                const ColmapImportOptions& options) {
  options.Check();
  const ColmapModel model = ReadColmapModel(model_dir);
  ColmapImportResult result;
  result.conversion = ConvertColmapModel(model, options);
  result.scan_dir = out_dir;
  const ColmapConversion& conv = result.conversion;
  result.num_views = static_cast<int>(conv.image_ids.size());
  const ScanLayout layout{out_dir};
  if (options.write_images) RequireDirectory(images_dir);
  ProgressBar bar("import-colmap", result.num_views, "view", options.progress);
  for (int i = 0; i < result.num_views; ++i) {
    const ColmapImage& im = model.images.at(conv.image_ids[i]);
    const ColmapCamera& cam = model.cameras.at(im.camera_id);
    if (options.write_images) {
      const fs::path src = images_dir / im.name;
      RequireFile(src);
      const cv::Size size = ReadImageSize(src);
      if (static_cast<uint64_t>(size.width) != cam.width ||
          static_cast<uint64_t>(size.height) != cam.height) {
        throw DataError(src.string() + ": image is " + std::to_string(size.width) + "x" +
                        std::to_string(size.height) + " but COLMAP camera " +
                        std::to_string(cam.camera_id) + " is " + std::to_string(cam.width) + "x" +
                        std::to_string(cam.height) +
                        " (pass the undistorted image folder that matches the model)");
      }
      char stem[16];
      std::snprintf(stem, sizeof(stem), "%08d", i);
      std::string ext = src.extension().string();
      std::transform(ext.begin(), ext.end(), ext.begin(), ::tolower);
      const fs::path dst = out_dir / "images" / (std::string(stem) + ".jpg");
      if (ext == ".jpg" || ext == ".jpeg") {
        WriteAtomically(dst, [&](const fs::path& tmp) {
          fs::copy_file(src, tmp, fs::copy_options::overwrite_existing);
        });
      } else {
        WriteImage(dst.parent_path() / (std::string(stem) + ".png"),
                   ReadImage(src, ImageColor::kRgb));
      }
    }
    WriteMvsCamera(layout.CameraPath(i), conv.cameras[i]);
    bar.Tick();
  }
  WritePairFile(layout.PairPath(), conv.pairs);
  WriteStreamAtomically(out_dir / "image_ids.txt", [&](std::ostream& out) {
    out << "# mvs_index colmap_image_id name (views re-indexed by ascending COLMAP image id)\n";
    for (int i = 0; i < result.num_views; ++i) {
      out << i << ' ' << conv.image_ids[i] << ' ' << conv.names[i] << '\n';
    }
  });
  bar.Finish();
  return result;
}

}  // namespace m3vs::io
