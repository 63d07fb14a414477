#include "m3vs/fusion/depth_fusion.h"

#include <algorithm>
#include <atomic>
#include <cmath>
#include <map>
#include <sstream>
#include <thread>

#include "m3vs/fusion/consistency.h"
#include "m3vs/util/errors.h"
#include "m3vs/util/parallel.h"
#include "m3vs/util/progress.h"
#include "m3vs/util/system.h"

namespace m3vs::fusion {
namespace {

constexpr int kRowsPerItem = 8;

struct PreparedView {
  const FusionView* view = nullptr;
  io::MvsCamera camera;  // at depth-map resolution
  // Depth pixel u = sx * image pixel x + ox (likewise y), for the colour lookup.
  double sx = 1.0, sy = 1.0, ox = 0.0, oy = 0.0;
  BackProjection back;
};

struct SourceLink {
  int view = 0;  // index into the prepared views
  PairGeometry geometry;
};

struct RefTask {
  int view = 0;
  std::vector<SourceLink> sources;
  cv::Mat fused;              // (H, W) CV_32FC1, averaged depth where kept, else 0
  cv::Mat photo, geo, final;  // (H, W) CV_8UC1
};

std::string SizeString(const cv::Mat& m) {
  return std::to_string(m.cols) + "x" + std::to_string(m.rows);
}

void CheckView(const FusionView& v) {
  const std::string name = "view " + std::to_string(v.id);
  if (v.depth.empty() || v.depth.type() != CV_32FC1)
    throw DataError(name + ": the depth map must be a non-empty CV_32FC1 image");
  if (v.image_size.width <= 0 || v.image_size.height <= 0)
    throw DataError(name + ": the camera's image size is not set");
  if (!v.confidence.empty() &&
      (v.confidence.type() != CV_32FC1 || v.confidence.size() != v.depth.size()))
    throw DataError(name + ": confidence map " + SizeString(v.confidence) +
                    " does not match the depth map " + SizeString(v.depth) +
                    " (both must be CV_32FC1)");
  if (!v.normal.empty() && (v.normal.type() != CV_32FC3 || v.normal.size() != v.depth.size()))
    throw DataError(name + ": normal map " + SizeString(v.normal) +
                    " does not match the depth map " + SizeString(v.depth) +
                    " (it must be CV_32FC3)");
  if (!v.image.empty() && (v.image.type() != CV_8UC3 || v.image.size() != v.image_size))
    throw DataError(name + ": image " + SizeString(v.image) + " does not match the camera's " +
                    std::to_string(v.image_size.width) + "x" + std::to_string(v.image_size.height) +
                    " (it must be CV_8UC3 RGB)");
}

// Filters rows [v0, v1) of one reference view.
void FilterRows(RefTask& task,
                const std::vector<PreparedView>& views,
                int v0,
                int v1,
                const FusionOptions& opt,
                const RemapSampler& sampler) {
  const FusionView& ref = *views[task.view].view;
  const int width = ref.depth.cols;
  const bool dynamic = opt.method == FusionMethod::kDynamic;
  const bool all_geo = opt.full_geo_mask || opt.keep_masks;
  const int num_src = static_cast<int>(task.sources.size());
  const int max_level = opt.dynamic_max_level;
  const int top_level = std::min(num_src, max_level);
  const float reproj2 = static_cast<float>(opt.max_reproj_error * opt.max_reproj_error);
  const float rel_thr = static_cast<float>(opt.max_relative_depth_diff);
  // float32 comparison, like numpy's `confidence > 0.8` on a float32 array.
  const float conf_thr = static_cast<float>(opt.confidence_threshold);
  double level_reproj2[64], level_rel[64];
  for (int n = 0; n <= max_level; ++n) {
    level_reproj2[n] = (n * opt.dynamic_reproj_base) * (n * opt.dynamic_reproj_base);
    level_rel[n] = n * opt.dynamic_relative_base;
  }
  thread_local std::vector<float> sum, xs_buf, ys_buf, ds_buf, d_act;
  thread_local std::vector<int> count;
  thread_local std::vector<int> level_hist;  // (W, max_level + 1): sources whose min level is n
  thread_local std::vector<uint8_t> active;
  sum.resize(width);
  xs_buf.resize(width);
  ys_buf.resize(width);
  ds_buf.resize(width);
  d_act.resize(width);
  count.resize(width);
  active.resize(width);
  if (dynamic) level_hist.resize(static_cast<size_t>(width) * (max_level + 1));
  for (int v = v0; v < v1; ++v) {
    const float* d_row = ref.depth.ptr<float>(v);
    const float* c_row = ref.confidence.empty() ? nullptr : ref.confidence.ptr<float>(v);
    uint8_t* photo_row = task.photo.ptr<uint8_t>(v);
    uint8_t* geo_row = task.geo.ptr<uint8_t>(v);
    uint8_t* final_row = task.final.ptr<uint8_t>(v);
    float* fused_row = task.fused.ptr<float>(v);
    for (int u = 0; u < width; ++u) {
      const float d = d_row[u];
      const bool photo = c_row == nullptr || c_row[u] > conf_thr;
      const bool has_depth = std::isfinite(d) && d > 0.f;
      photo_row[u] = photo ? 255 : 0;
      active[u] = has_depth && (photo || all_geo);
      d_act[u] = active[u] ? d : 0.f;
      sum[u] = d;
      count[u] = 0;
    }
    if (dynamic) std::fill(level_hist.begin(), level_hist.end(), 0);
    for (const SourceLink& link : task.sources) {
      const FloatImageView src_depth(views[link.view].view->depth);
      const PairGeometry& g = link.geometry;
      // a * [u v 1] = row_base + u * a.col(0), in float: the errors (~1e-4 px) are far below
      // the thresholds.
      const Eigen::Vector3f row_base =
          (g.src_from_ref_pixel.col(1) * v + g.src_from_ref_pixel.col(2)).cast<float>();
      const Eigen::Vector3f du = g.src_from_ref_pixel.col(0).cast<float>();
      const Eigen::Vector3f b = g.src_from_ref_offset.cast<float>();
      const Eigen::Matrix3f c = g.ref_from_src_pixel.cast<float>();
      const Eigen::Vector3f e = g.ref_from_src_offset.cast<float>();
      const float fv = static_cast<float>(v);
      if (!dynamic) {
        // Three passes over the row so that the projection and the test vectorise; only the
        // bilinear sampling is scalar. Same arithmetic as the scalar loop below.
        float* __restrict xs_p = xs_buf.data();
        float* __restrict ys_p = ys_buf.data();
        float* __restrict ds_p = ds_buf.data();
        const float* __restrict da = d_act.data();
        for (int u = 0; u < width; ++u) {
          const float d = da[u], fu = static_cast<float>(u);
          const float qz = d * (row_base.z() + fu * du.z()) + b.z();
          const float inv_qz = 1.f / qz;
          const float xs = (d * (row_base.x() + fu * du.x()) + b.x()) * inv_qz;
          xs_p[u] = qz > 0.f ? xs : 1e30f;  // behind the source camera: the sampler gives 0
          ys_p[u] = (d * (row_base.y() + fu * du.y()) + b.y()) * inv_qz;
        }
        for (int u = 0; u < width; ++u)
          ds_p[u] = active[u] ? sampler.Sample(src_depth, xs_p[u], ys_p[u]) : 0.f;
        int* __restrict cnt = count.data();
        float* __restrict sm = sum.data();
        for (int u = 0; u < width; ++u) {
          const float d = da[u], fu = static_cast<float>(u), ds = ds_p[u];
          const float xs = xs_p[u], ys = ys_p[u];
          const float pz = ds * (c(2, 0) * xs + c(2, 1) * ys + c(2, 2)) + e.z();
          const float px = ds * (c(0, 0) * xs + c(0, 1) * ys + c(0, 2)) + e.x();
          const float py = ds * (c(1, 0) * xs + c(1, 1) * ys + c(1, 2)) + e.y();
          const float ex = px - fu * pz, ey = py - fv * pz;
          const float err2 = ex * ex + ey * ey, pz2 = pz * pz;
          const float diff = std::fabs(pz - d);
          const bool pass =
              (ds != 0.f) & (pz > 0.f) & (err2 < reproj2 * pz2) & (diff < rel_thr * d);
          cnt[u] += pass;
          sm[u] += pass ? pz : 0.f;
        }
        continue;
      }
      for (int u = 0; u < width; ++u) {
        if (!active[u]) continue;
        const float d = d_row[u];
        const float fu = static_cast<float>(u);
        const float qz = d * (row_base.z() + fu * du.z()) + b.z();
        if (!(qz > 0.f)) continue;  // behind the source camera
        const float inv_qz = 1.f / qz;
        const float xs = (d * (row_base.x() + fu * du.x()) + b.x()) * inv_qz;
        const float ys = (d * (row_base.y() + fu * du.y()) + b.y()) * inv_qz;
        const float ds = sampler.Sample(src_depth, xs, ys);
        // Outside the source or no depth there: never consistent (the release would reproject
        // the source camera centre instead, which can only pass by accident).
        if (ds == 0.f) continue;
        const float pz = ds * (c(2, 0) * xs + c(2, 1) * ys + c(2, 2)) + e.z();
        if (!(pz > 0.f)) continue;  // |pz - d| / d >= 1 anyway
        const float px = ds * (c(0, 0) * xs + c(0, 1) * ys + c(0, 2)) + e.x();
        const float py = ds * (c(1, 0) * xs + c(1, 1) * ys + c(1, 2)) + e.y();
        // Reprojection error and relative depth difference, without divisions:
        //   |(px, py) / pz - (u, v)|^2 = |(px - u pz, py - v pz)|^2 / pz^2.
        const float ex = px - fu * pz, ey = py - fv * pz;
        const float err2 = ex * ex + ey * ey, pz2 = pz * pz;
        const float diff = std::fabs(pz - d);
        if (!dynamic) {
          if (err2 < reproj2 * pz2 && diff < rel_thr * d) {
            ++count[u];
            sum[u] += pz;
          }
          continue;
        }
        const int level = MinimalPassingLevel(
            err2 / pz2, diff / d, level_reproj2, level_rel, opt.dynamic_min_level, max_level);
        if (level > 0) {
          ++level_hist[static_cast<size_t>(u) * (max_level + 1) + level];
          ++count[u];  // passes the loosest level too (levels are nested): averaged
          sum[u] += pz;
        }
      }
    }
    for (int u = 0; u < width; ++u) {
      bool geo = false;
      if (active[u]) {
        if (!dynamic) {
          geo = count[u] >= opt.min_consistent_views;
        } else {
          geo = DynamicConsistent(&level_hist[static_cast<size_t>(u) * (max_level + 1)],
                                  opt.dynamic_min_level,
                                  top_level);
        }
      }
      geo_row[u] = geo ? 255 : 0;
      const bool keep = geo && photo_row[u];
      final_row[u] = keep ? 255 : 0;
      fused_row[u] = keep ? sum[u] / static_cast<float>(1 + count[u]) : 0.f;
    }
  }
}

}  // namespace

std::string ToString(FusionMethod method) {
  switch (method) {
    case FusionMethod::kMvsnet:
      return "mvsnet";
    case FusionMethod::kDynamic:
      return "dypcd";
  }
  return "unknown";
}

FusionMethod ParseFusionMethod(const std::string& name) {
  if (name == "mvsnet" || name == "normal") return FusionMethod::kMvsnet;
  if (name == "dypcd" || name == "dynamic") return FusionMethod::kDynamic;
  throw InvalidArgument("unknown fusion method '" + name + "' (expected mvsnet or dypcd)");
}

void FusionOptions::Check() const {
  CheckArg(std::isfinite(confidence_threshold), "confidence_threshold must be finite");
  CheckArg(confidence_quantile >= 0 && confidence_quantile < 1,
           "confidence_quantile must lie in [0, 1)");
  CheckArg(max_reproj_error > 0 && std::isfinite(max_reproj_error), "max_reproj_error must be > 0");
  CheckArg(max_relative_depth_diff > 0 && std::isfinite(max_relative_depth_diff),
           "max_relative_depth_diff must be > 0");
  CheckArg(min_consistent_views >= 0, "min_consistent_views must be >= 0");
  CheckArg(dynamic_reproj_base > 0 && std::isfinite(dynamic_reproj_base),
           "dynamic_reproj_base must be > 0");
  CheckArg(dynamic_relative_base > 0 && std::isfinite(dynamic_relative_base),
           "dynamic_relative_base must be > 0");
  CheckArg(dynamic_min_level >= 1 && dynamic_min_level <= dynamic_max_level,
           "dynamic levels must satisfy 1 <= dynamic_min_level <= dynamic_max_level");
  CheckArg(dynamic_max_level <= 60, "dynamic_max_level must be <= 60");
  CheckArg(depth_scale >= 0 && std::isfinite(depth_scale), "depth_scale must be >= 0 (0 = auto)");
}

std::string FusionOptions::ToString() const {
  std::ostringstream s;
  s << "FusionOptions(method=" << fusion::ToString(method)
    << ", confidence_threshold=" << confidence_threshold;
  if (confidence_quantile > 0) s << ", confidence_quantile=" << confidence_quantile;
  s << ", num_sources=" << num_sources;
  if (method == FusionMethod::kMvsnet) {
    s << ", max_reproj_error=" << max_reproj_error
      << ", max_relative_depth_diff=" << max_relative_depth_diff
      << ", min_consistent_views=" << min_consistent_views;
  } else {
    s << ", dynamic_reproj_base=" << dynamic_reproj_base
      << ", dynamic_relative_base=" << dynamic_relative_base << ", levels=[" << dynamic_min_level
      << ", " << dynamic_max_level << "]";
  }
  s << ", depth_scale=" << (depth_scale > 0 ? std::to_string(depth_scale) : std::string("auto"))
    << ", threads=" << threads << ")";
  return s.str();
}

double SceneConfidenceThreshold(const std::vector<FusionView>& views,
                                const FusionOptions& options) {
  if (options.confidence_quantile <= 0) return options.confidence_threshold;
  std::vector<float> values;
  for (const FusionView& v : views) {
    if (v.confidence.empty() || v.confidence.size() != v.depth.size()) continue;
    for (int y = 0; y < v.depth.rows; ++y) {
      const float* d = v.depth.ptr<float>(y);
      const float* c = v.confidence.ptr<float>(y);
      for (int x = 0; x < v.depth.cols; ++x) {
        if (std::isfinite(d[x]) && d[x] > 0 && std::isfinite(c[x])) values.push_back(c[x]);
      }
    }
  }
  if (values.empty()) return options.confidence_threshold;
  const size_t k =
      std::min(values.size() - 1, static_cast<size_t>(options.confidence_quantile * values.size()));
  std::nth_element(values.begin(), values.begin() + k, values.end());
  return std::min(options.confidence_threshold, static_cast<double>(values[k]));
}

FusionResult FuseDepthMaps(const std::vector<FusionView>& views,
                           const io::PairFile& pairs,
                           const FusionOptions& options_in) {
  options_in.Check();
  FusionOptions options = options_in;
  options.confidence_threshold = SceneConfidenceThreshold(views, options_in);
  Timer timer;
  std::map<int, int> index_of;
  for (size_t i = 0; i < views.size(); ++i) {
    if (!index_of.emplace(views[i].id, static_cast<int>(i)).second)
      throw DataError("view " + std::to_string(views[i].id) + " is given twice");
  }
  auto find_view = [&](int id, const std::string& role) {
    auto it = index_of.find(id);
    if (it == index_of.end())
      throw DataError("view " + std::to_string(id) + " (" + role +
                      " in pair.txt) has no depth map / camera");
    return it->second;
  };
  if (pairs.views.empty()) throw DataError("pair.txt lists no views");

  // Prepare only the views that are used, once each.
  std::vector<PreparedView> prepared(views.size());
  std::vector<uint8_t> is_prepared(views.size(), 0);
  auto prepare = [&](int index) {
    if (is_prepared[index]) return;
    const FusionView& v = views[index];
    CheckView(v);
    PreparedView& p = prepared[index];
    p.view = &v;
    if (v.depth_camera) {
      const std::string name = "view " + std::to_string(v.id);
      if (!v.depth_camera->SamePose(v.camera))
        throw DataError(name + ": the depth map's camera has another extrinsic than the view's");
      p.camera = *v.depth_camera;
      p.sx = p.camera.K(0, 0) / v.camera.K(0, 0);
      p.sy = p.camera.K(1, 1) / v.camera.K(1, 1);
      p.ox = p.camera.K(0, 2) - p.sx * v.camera.K(0, 2);
      p.oy = p.camera.K(1, 2) - p.sy * v.camera.K(1, 2);
      if (!(p.sx > 0 && p.sy > 0 && std::isfinite(p.sx) && std::isfinite(p.sy) &&
            std::isfinite(p.ox) && std::isfinite(p.oy)))
        throw DataError(name + ": the focal lengths of the depth map's camera and the view's " +
                        "camera must be positive");
    } else {
      const DepthScale scale = ComputeDepthScale(v.image_size, v.depth.size(), options.depth_scale);
      p.camera = v.camera.Scaled(scale.sx, scale.sy);
      p.sx = scale.sx;
      p.sy = scale.sy;
    }
    try {
      p.back = ComputeBackProjection(p.camera);
    } catch (const InvalidArgument& e) {
      throw DataError("view " + std::to_string(v.id) + ": " + e.what());
    }
    is_prepared[index] = 1;
  };

  std::vector<RefTask> tasks;
  tasks.reserve(pairs.views.size());
  for (const io::ViewPair& pair : pairs.views) {
    RefTask task;
    task.view = find_view(pair.ref_id, "reference");
    prepare(task.view);
    int n = static_cast<int>(pair.sources.size());
    if (options.num_sources > 0) n = std::min(n, options.num_sources);
    for (int k = 0; k < n; ++k) {
      const int src = find_view(pair.sources[k].first, "source of " + std::to_string(pair.ref_id));
      prepare(src);
      SourceLink link;
      link.view = src;
      try {
        link.geometry = ComputePairGeometry(prepared[task.view].camera, prepared[src].camera);
      } catch (const InvalidArgument& e) {
        throw DataError("views " + std::to_string(pair.ref_id) + "/" +
                        std::to_string(pair.sources[k].first) + ": " + e.what());
      }
      task.sources.push_back(link);
    }
    const cv::Size size = views[task.view].depth.size();
    task.fused.create(size, CV_32FC1);
    task.photo.create(size, CV_8UC1);
    task.geo.create(size, CV_8UC1);
    task.final.create(size, CV_8UC1);
    tasks.push_back(std::move(task));
  }
  const bool any_image = std::any_of(
      tasks.begin(), tasks.end(), [&](const RefTask& t) { return !views[t.view].image.empty(); });
  const bool all_image = std::all_of(
      tasks.begin(), tasks.end(), [&](const RefTask& t) { return !views[t.view].image.empty(); });
  const bool any_normal = std::any_of(
      tasks.begin(), tasks.end(), [&](const RefTask& t) { return !views[t.view].normal.empty(); });
  const bool all_normal = std::all_of(
      tasks.begin(), tasks.end(), [&](const RefTask& t) { return !views[t.view].normal.empty(); });
  if (any_image != all_image) throw DataError("some reference views have an image, others not");
  if (any_normal != all_normal)
    throw DataError("some reference views have a normal map, others not");

  // Work items: blocks of rows of every reference view.
  std::vector<std::pair<int, int>> items;  // (task, first row)
  int64_t total_rows = 0;
  for (size_t t = 0; t < tasks.size(); ++t) {
    const int rows = tasks[t].fused.rows;
    total_rows += rows;
    for (int r = 0; r < rows; r += kRowsPerItem) items.emplace_back(static_cast<int>(t), r);
  }
  const RemapSampler sampler;
  ProgressBar progress("fusion", total_rows, "row", options.show_progress);
  ParallelForDynamic(static_cast<int64_t>(items.size()), options.threads, [&](int64_t i) {
    RefTask& task = tasks[items[i].first];
    const int r0 = items[i].second, r1 = std::min(r0 + kRowsPerItem, task.fused.rows);
    FilterRows(task, prepared, r0, r1, options, sampler);
    progress.Tick(r1 - r0);
  });

  // Count, then back-project in parallel into disjoint ranges of the cloud.
  FusionResult result;
  result.confidence_threshold = options.confidence_threshold;
  result.stats.resize(tasks.size());
  std::vector<int64_t> offsets(tasks.size() + 1, 0);
  for (size_t t = 0; t < tasks.size(); ++t) {
    ViewFusionStats& s = result.stats[t];
    s.id = views[tasks[t].view].id;
    s.num_sources = static_cast<int>(tasks[t].sources.size());
    const cv::Mat& depth = views[tasks[t].view].depth;
    for (int v = 0; v < depth.rows; ++v) {
      const float* d = depth.ptr<float>(v);
      const uint8_t* p = tasks[t].photo.ptr<uint8_t>(v);
      const uint8_t* g = tasks[t].geo.ptr<uint8_t>(v);
      const uint8_t* f = tasks[t].final.ptr<uint8_t>(v);
      for (int u = 0; u < depth.cols; ++u) {
        s.valid += std::isfinite(d[u]) && d[u] > 0.f;
        s.photo += p[u] != 0;
        s.geo += g[u] != 0;
        s.fused += f[u] != 0;
      }
    }
    offsets[t + 1] = offsets[t] + s.fused;
  }
  io::PointCloud& cloud = result.cloud;
  cloud.points.resize(offsets.back());
  if (all_image) cloud.colors.resize(offsets.back());
  if (all_normal) cloud.normals.resize(offsets.back());
  ParallelForDynamic(static_cast<int64_t>(tasks.size()), options.threads, [&](int64_t t) {
    const RefTask& task = tasks[t];
    const PreparedView& pv = prepared[task.view];
    const FusionView& view = *pv.view;
    int64_t k = offsets[t];
    for (int v = 0; v < task.fused.rows; ++v) {
      const float* fused = task.fused.ptr<float>(v);
      const int img_y = std::clamp(
          static_cast<int>(std::lround((v - pv.oy) / pv.sy)), 0, view.image_size.height - 1);
      for (int u = 0; u < task.fused.cols; ++u) {
        if (fused[u] == 0.f) continue;
        const double d = fused[u];
        const Eigen::Vector3d x =
            d * (pv.back.world_from_pixel * Eigen::Vector3d(u, v, 1.0)) + pv.back.world_offset;
        cloud.points[k] = x.cast<float>();
        if (all_image) {
          const int img_x = std::clamp(
              static_cast<int>(std::lround((u - pv.ox) / pv.sx)), 0, view.image_size.width - 1);
          const cv::Vec3b& c = view.image.at<cv::Vec3b>(img_y, img_x);
          cloud.colors[k] = {c[0], c[1], c[2]};
        }
        if (all_normal) {
          const cv::Vec3f& n = view.normal.at<cv::Vec3f>(v, u);
          Eigen::Vector3d nw = pv.back.world_from_cam_rotation * Eigen::Vector3d(n[0], n[1], n[2]);
          const double len = nw.norm();
          if (len > 0 && std::isfinite(len)) nw /= len;
          cloud.normals[k] = nw.cast<float>();
        }
        ++k;
      }
    }
  });
  if (options.keep_masks) {
    for (RefTask& task : tasks) {
      result.masks.push_back({views[task.view].id, task.photo, task.geo, task.final});
    }
  }
  result.seconds = timer.Seconds();
  int64_t fused = cloud.size();
  progress.Finish(std::to_string(fused) + " points");
  return result;
}

}  // namespace m3vs::fusion
