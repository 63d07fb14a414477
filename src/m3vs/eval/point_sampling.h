// Point-set reductions used by the evaluation protocols.
#pragma once

#include <Eigen/Core>
#include <cstdint>
#include <vector>

namespace m3vs::eval {

// DTU's reducePts_haa (and DTUeval-python's downsampling): visit the points in a random order
// (seeded Fisher-Yates, so the result is reproducible) and keep a point unless an earlier *kept*
// point lies within `radius` (inclusive, |p - q| <= radius). Returns the kept indices in a
// spatially coherent order (by voxel cell; this makes later nearest-neighbour queries cache
// friendly). Non-finite points are never kept.
//
// Implementation (exact, not an approximation): the greedy result is the lexicographically first
// maximal independent set of the radius graph under the random ranks, so it is computed by
// rounds over a voxel grid of cell size >= radius (points sorted by cell; the 27 neighbouring
// cells of a cell are found by a monotone sweep over the sorted cell keys): a point is decided
// "kept" once every lower-ranked neighbour within radius is decided "removed", and "removed" as
// soon as one of them is kept. Rounds run in parallel; the result does not depend on the thread
// count or timing.
std::vector<int64_t> ReducePoints(const std::vector<Eigen::Vector3f>& points,
                                  double radius,
                                  uint64_t seed,
                                  int threads = 0);

// Open3D's PointCloud::VoxelDownSample: grid origin = min_bound - voxel/2, voxel index =
// floor((p - origin) / voxel), one output point per occupied voxel = the mean of its points
// (double precision). Output order: ascending voxel key (Open3D's is hash order; it does not
// matter for the metrics). Non-finite points are dropped.
std::vector<Eigen::Vector3f> VoxelDownsample(const std::vector<Eigen::Vector3f>& points,
                                             double voxel_size);

}  // namespace m3vs::eval
