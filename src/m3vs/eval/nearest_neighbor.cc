#include "m3vs/eval/nearest_neighbor.h"

#include <nanoflann.hpp>

#include <algorithm>
#include <atomic>
#include <cmath>
#include <limits>
#include <thread>

#include "m3vs/util/parallel.h"
#include "m3vs/util/system.h"

namespace m3vs::eval {
namespace {

struct CloudAdaptor {
  const std::vector<Eigen::Vector3f>* points;
  size_t kdtree_get_point_count() const { return points->size(); }
  float kdtree_get_pt(size_t i, size_t dim) const { return (*points)[i][dim]; }
  template <class Box>
  bool kdtree_get_bbox(Box&) const {
    return false;
  }
};

using Tree = nanoflann::KDTreeSingleIndexAdaptor<nanoflann::L2_Simple_Adaptor<float, CloudAdaptor>,
                                                 CloudAdaptor,
                                                 3,
                                                 uint32_t>;

}  // namespace

struct PointKdTree::Impl {
  CloudAdaptor adaptor;
  std::unique_ptr<Tree> tree;
  // The points in the tree's leaf order, so that a leaf's points are contiguous in memory (the
  // tree then reads them without cache misses); original[k] = index of sorted[k] in the input.
  std::vector<Eigen::Vector3f> sorted;
  std::vector<uint32_t> original;
};

PointKdTree::PointKdTree(const std::vector<Eigen::Vector3f>* points, int leaf_size)
    : points_(points), impl_(std::make_unique<Impl>()) {
  impl_->adaptor.points = points;
  if (!points->empty()) {
    impl_->tree = std::make_unique<Tree>(
        3, impl_->adaptor, nanoflann::KDTreeSingleIndexAdaptorParams(std::max(leaf_size, 1)));
    auto& acc = impl_->tree->vAcc;
    impl_->sorted.resize(acc.size());
    impl_->original.assign(acc.begin(), acc.end());
    for (size_t k = 0; k < acc.size(); ++k) {
      impl_->sorted[k] = (*points)[acc[k]];
      acc[k] = static_cast<uint32_t>(k);
    }
    impl_->adaptor.points = &impl_->sorted;  // the tree holds a reference to this adaptor
  }
}

PointKdTree::~PointKdTree() = default;

float PointKdTree::Nearest(const Eigen::Vector3f& query, int64_t* index) const {
  if (!impl_->tree) {
    if (index) *index = -1;
    return std::numeric_limits<float>::infinity();
  }
  uint32_t idx = 0;
  float dist2 = std::numeric_limits<float>::infinity();
  nanoflann::KNNResultSet<float, uint32_t> result(1);
  result.init(&idx, &dist2);
  impl_->tree->findNeighbors(result, query.data(), nanoflann::SearchParams(32, 0.f, false));
  if (index) *index = impl_->original[idx];
  return std::sqrt(dist2);
}

TwoWayDistances NearestDistancesBothWays(const std::vector<Eigen::Vector3f>& a,
                                         const std::vector<Eigen::Vector3f>& b,
                                         int threads) {
  std::unique_ptr<PointKdTree> a_tree, b_tree;
  {
    std::thread build([&] { b_tree = std::make_unique<PointKdTree>(&b); });
    a_tree = std::make_unique<PointKdTree>(&a);
    build.join();
  }
  TwoWayDistances d;
  d.a_to_b = NearestDistances(*b_tree, a, nullptr, threads);
  d.b_to_a = NearestDistances(*a_tree, b, nullptr, threads);
  return d;
}

std::vector<float> NearestDistances(const PointKdTree& tree,
                                    const std::vector<Eigen::Vector3f>& queries,
                                    const std::vector<int64_t>* indices,
                                    int threads) {
  const int64_t n =
      indices ? static_cast<int64_t>(indices->size()) : static_cast<int64_t>(queries.size());
  std::vector<float> out(n);
  constexpr int64_t kBlock = 4096;
  ParallelForDynamic((n + kBlock - 1) / kBlock, threads, [&](int64_t b) {
    const int64_t lo = b * kBlock, hi = std::min(n, lo + kBlock);
    for (int64_t i = lo; i < hi; ++i) out[i] = tree.Nearest(queries[indices ? (*indices)[i] : i]);
  });
  return out;
}

}  // namespace m3vs::eval
