#include "m3vs/eval/error_cloud.h"

#include <algorithm>

#include "m3vs/util/errors.h"

namespace m3vs::eval {

io::PointCloud ColorByError(const std::vector<Eigen::Vector3f>& points,
                            const std::vector<float>& errors,
                            double vis_max,
                            double outlier_threshold) {
  CheckArg(points.size() == errors.size(), "ColorByError: one error per point is required");
  CheckArg(vis_max > 0, "ColorByError: vis_max must be > 0");
  io::PointCloud cloud;
  cloud.points = points;
  cloud.colors.resize(points.size());
  for (size_t i = 0; i < points.size(); ++i) {
    const float e = errors[i];
    if (std::isnan(e)) {
      cloud.colors[i] = {0, 0, 255};
    } else if (e >= outlier_threshold) {
      cloud.colors[i] = {0, 255, 0};
    } else {
      const double a = std::clamp(e / vis_max, 0.0, 1.0);  // R * a + W * (1 - a)
      const auto gb = static_cast<uint8_t>(std::lround(255.0 * (1.0 - a)));
      cloud.colors[i] = {255, gb, gb};
    }
  }
  return cloud;
}

void WriteErrorCloud(const std::filesystem::path& path,
                     const std::vector<Eigen::Vector3f>& points,
                     const std::vector<float>& errors,
                     double vis_max,
                     double outlier_threshold) {
  io::WritePly(path, ColorByError(points, errors, vis_max, outlier_threshold));
}

std::filesystem::path WithSuffix(const std::filesystem::path& path, const std::string& suffix) {
  std::filesystem::path out = path.parent_path() / (path.stem().string() + suffix);
  out += path.has_extension() ? path.extension() : std::filesystem::path(".ply");
  return out;
}

}  // namespace m3vs::eval
