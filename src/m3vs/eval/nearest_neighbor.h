// Nearest-neighbour distances between point sets: a nanoflann KD-tree (float, L2) over a borrowed
// point vector, queried from several threads.
#pragma once

#include <Eigen/Core>
#include <cstdint>
#include <functional>
#include <memory>
#include <vector>

namespace m3vs::eval {

class PointKdTree {
 public:
  // Builds the tree over `points`, which must outlive the tree. An empty set is allowed (every
  // query then returns +inf).
  explicit PointKdTree(const std::vector<Eigen::Vector3f>* points, int leaf_size = 16);
  ~PointKdTree();
  PointKdTree(const PointKdTree&) = delete;
  PointKdTree& operator=(const PointKdTree&) = delete;

  // Distance (not squared) to the nearest point, +inf for an empty set; *index (if given) gets
  // its index or -1.
  float Nearest(const Eigen::Vector3f& query, int64_t* index = nullptr) const;
  size_t size() const { return points_->size(); }

 private:
  struct Impl;
  const std::vector<Eigen::Vector3f>* points_;
  std::unique_ptr<Impl> impl_;
};

// distances[i] = distance from queries[indices[i]] (or queries[i] when `indices` is null) to the
// nearest point of `tree`. Multi-threaded (threads <= 0: every core).
std::vector<float> NearestDistances(const PointKdTree& tree,
                                    const std::vector<Eigen::Vector3f>& queries,
                                    const std::vector<int64_t>* indices = nullptr,
                                    int threads = 0);

// Both directions between two clouds: a's nearest distances to b and b's to a (accuracy and
// completeness, precision and recall). The two trees are built concurrently.
struct TwoWayDistances {
  std::vector<float> a_to_b;  // (|a|)
  std::vector<float> b_to_a;  // (|b|)
};
TwoWayDistances NearestDistancesBothWays(const std::vector<Eigen::Vector3f>& a,
                                         const std::vector<Eigen::Vector3f>& b,
                                         int threads = 0);

}  // namespace m3vs::eval
