// PLY point clouds. Reads ASCII and binary_little_endian vertex elements (x y z, optional
// nx ny nz and red green blue; other properties are skipped). Writes binary_little_endian with
// x y z float, then nx ny nz float if present, then red green blue uchar if present.
// binary_big_endian files are rejected (FormatError, unsupported); declared counts are checked
// against the file size before anything is allocated. See docs/formats.md.
#pragma once

#include <Eigen/Core>
#include <array>
#include <cstdint>
#include <filesystem>
#include <vector>

namespace m3vs::io {

struct PointCloud {
  std::vector<Eigen::Vector3f> points;
  std::vector<Eigen::Vector3f> normals;        // empty or points.size()
  std::vector<std::array<uint8_t, 3>> colors;  // empty or points.size(), RGB

  size_t size() const { return points.size(); }
  bool empty() const { return points.empty(); }
};

PointCloud ReadPly(const std::filesystem::path& path);
void WritePly(const std::filesystem::path& path, const PointCloud& cloud);

}  // namespace m3vs::io
