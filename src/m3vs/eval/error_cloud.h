// Error-coloured point clouds (DTUeval-python's scheme): points that were not evaluated are
// blue, evaluated points blend from white (0) to red (>= vis_max), and outliers (error >=
// outlier_threshold, discarded by the metric) are green.
#pragma once

#include <Eigen/Core>
#include <cmath>
#include <filesystem>
#include <vector>

#include "m3vs/io/ply.h"

namespace m3vs::eval {

// errors: one per point; NaN = not evaluated.
io::PointCloud ColorByError(const std::vector<Eigen::Vector3f>& points,
                            const std::vector<float>& errors,
                            double vis_max,
                            double outlier_threshold);

// Writes ColorByError(...) as a binary PLY, atomically.
void WriteErrorCloud(const std::filesystem::path& path,
                     const std::vector<Eigen::Vector3f>& points,
                     const std::vector<float>& errors,
                     double vis_max,
                     double outlier_threshold);

// "dir/name.ply" + suffix -> "dir/name<suffix>.ply" (e.g. "_acc").
std::filesystem::path WithSuffix(const std::filesystem::path& path, const std::string& suffix);

}  // namespace m3vs::eval
