// MATLAB .mat files (v5/v7, through matio) for DTU's evaluation masks:
//   ObsMask<N>_10.mat: BB (2x3: min and max corner, mm), Res (voxel size), ObsMask (logical X*Y*Z)
//   Plane<N>.mat:      P (4x1 plane; a point X is above the plane when P' * [X; 1] > 0)
#pragma once

#include <Eigen/Core>
#include <array>
#include <cstdint>
#include <filesystem>
#include <vector>

namespace m3vs::io {

struct ObsMask {
  Eigen::Vector3d bb_min = Eigen::Vector3d::Zero();
  Eigen::Vector3d bb_max = Eigen::Vector3d::Zero();
  double resolution = 1.0;                  // Res
  std::array<int64_t, 3> dims = {0, 0, 0};  // X, Y, Z voxels
  std::vector<uint8_t> mask;                // column-major: x + X * (y + Y * z), as MATLAB

  // Voxel (0-based) lookup; false outside the grid.
  bool At(int64_t x, int64_t y, int64_t z) const;
};

// Readers accept v5 and v7 (zlib-compressed v5) files; numeric variables of any real class are
// converted to double, ObsMask may be logical, uint8 or double (nonzero = observed).
// Errors: IoError (missing/unreadable), FormatError (not a MAT file, variable missing, wrong size
// or type).
ObsMask ReadObsMask(const std::filesystem::path& path);
Eigen::Vector4d ReadPlane(const std::filesystem::path& path);

enum class MatVersion { kV5, kV7Compressed };
// Writes atomically. ObsMask is stored as a logical array, BB and Res as double.
void WriteObsMask(const std::filesystem::path& path,
                  const ObsMask& mask,
                  MatVersion version = MatVersion::kV7Compressed);
void WritePlane(const std::filesystem::path& path,
                const Eigen::Vector4d& plane,
                MatVersion version = MatVersion::kV7Compressed);

}  // namespace m3vs::io
