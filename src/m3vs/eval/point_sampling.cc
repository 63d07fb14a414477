#include "m3vs/eval/point_sampling.h"

#include <algorithm>
#include <array>
#include <atomic>
#include <cmath>
#include <limits>
#include <memory>
#include <random>

#include "m3vs/eval/nearest_neighbor.h"
#include "m3vs/util/errors.h"
#include "m3vs/util/parallel.h"

namespace m3vs::eval {
namespace {

constexpr int kBits = 21;
constexpr int64_t kMaxCoord = (int64_t{1} << kBits) - 4;  // + 1 offset + 1 neighbour, < 2^21

bool Finite(const Eigen::Vector3f& p) { return p.allFinite(); }

uint64_t Key(int64_t x, int64_t y, int64_t z) {
  return (static_cast<uint64_t>(x) << (2 * kBits)) | (static_cast<uint64_t>(y) << kBits) |
         static_cast<uint64_t>(z);
}

enum : uint8_t { kUndecided = 0, kKept = 1, kRemoved = 2 };

}  // namespace

std::vector<int64_t> ReducePoints(const std::vector<Eigen::Vector3f>& points,
                                  double radius,
                                  uint64_t seed,
                                  int threads) {
  CheckArg(radius > 0 && std::isfinite(radius), "ReducePoints: radius must be > 0");
  const int64_t total = static_cast<int64_t>(points.size());
  CheckArg(total < (int64_t{1} << 32) - 1, "ReducePoints: at most 2^32 - 2 points");
  // Random visiting order over all points: rank[i] = position of point i in the order.
  std::vector<uint32_t> order(total);
  for (int64_t i = 0; i < total; ++i) order[i] = static_cast<uint32_t>(i);
  std::mt19937_64 rng(seed);
  for (int64_t i = total - 1; i > 0; --i) {
    const int64_t j = static_cast<int64_t>(rng() % static_cast<uint64_t>(i + 1));
    std::swap(order[i], order[j]);
  }
  std::vector<uint32_t> rank(total);
  for (int64_t k = 0; k < total; ++k) rank[order[k]] = static_cast<uint32_t>(k);
  order.clear();
  order.shrink_to_fit();

  Eigen::Vector3d lo = Eigen::Vector3d::Constant(std::numeric_limits<double>::infinity());
  Eigen::Vector3d hi = -lo;
  int64_t n = 0;
  for (const auto& p : points) {
    if (!Finite(p)) continue;
    lo = lo.cwiseMin(p.cast<double>());
    hi = hi.cwiseMax(p.cast<double>());
    ++n;
  }
  if (n == 0) return {};
  double cell = radius;
  const double extent = (hi - lo).maxCoeff();
  if (extent / cell >= static_cast<double>(kMaxCoord)) cell = extent / (kMaxCoord - 1);

  // Points sorted by cell key.
  struct Entry {
    uint64_t key;
    uint32_t id;
  };
  std::vector<Entry> entries;
  entries.reserve(n);
  for (int64_t i = 0; i < total; ++i) {
    const Eigen::Vector3f& p = points[i];
    if (!Finite(p)) continue;
    const int64_t x = static_cast<int64_t>(std::floor((p.x() - lo.x()) / cell)) + 1;
    const int64_t y = static_cast<int64_t>(std::floor((p.y() - lo.y()) / cell)) + 1;
    const int64_t z = static_cast<int64_t>(std::floor((p.z() - lo.z()) / cell)) + 1;
    entries.push_back({Key(x, y, z), static_cast<uint32_t>(i)});
  }
  std::sort(entries.begin(), entries.end(), [](const Entry& a, const Entry& b) {
    return a.key < b.key || (a.key == b.key && a.id < b.id);
  });
  std::vector<Eigen::Vector3f> pts(n);
  std::vector<uint32_t> rk(n);
  std::vector<uint64_t> cell_keys;
  std::vector<int64_t> cell_start;
  for (int64_t i = 0; i < n; ++i) {
    pts[i] = points[entries[i].id];
    rk[i] = rank[entries[i].id];
    if (i == 0 || entries[i].key != entries[i - 1].key) {
      cell_keys.push_back(entries[i].key);
      cell_start.push_back(i);
    }
  }
  cell_start.push_back(n);
  const int64_t num_cells = static_cast<int64_t>(cell_keys.size());
  rank.clear();
  rank.shrink_to_fit();

  std::unique_ptr<std::atomic<uint8_t>[]> state(new std::atomic<uint8_t>[n]);
  for (int64_t i = 0; i < n; ++i) state[i].store(kUndecided, std::memory_order_relaxed);
  const double r2 = radius * radius;
  // Key offsets of the 9 (dx, dy) columns; each column is the 3 consecutive keys z-1..z+1.
  std::array<int64_t, 9> offsets;
  for (int k = 0; k < 9; ++k) {
    const int64_t dx = k / 3 - 1, dy = k % 3 - 1;
    offsets[k] = dx * (int64_t{1} << (2 * kBits)) + dy * (int64_t{1} << kBits);
  }
  constexpr int64_t kCellsPerBlock = 2048;
  const int64_t blocks = (num_cells + kCellsPerBlock - 1) / kCellsPerBlock;
  std::atomic<int64_t> undecided{n};
  while (undecided.load() > 0) {
    ParallelForDynamic(blocks, threads, [&](int64_t b) {
      const int64_t c0 = b * kCellsPerBlock, c1 = std::min(num_cells, c0 + kCellsPerBlock);
      std::array<int64_t, 9> ptr;
      for (int k = 0; k < 9; ++k) {
        const uint64_t target = cell_keys[c0] + offsets[k] - 1;
        ptr[k] = std::lower_bound(cell_keys.begin(), cell_keys.end(), target) - cell_keys.begin();
      }
      int64_t decided = 0;
      for (int64_t c = c0; c < c1; ++c) {
        bool any = false;
        for (int64_t i = cell_start[c]; i < cell_start[c + 1] && !any; ++i)
          any = state[i].load(std::memory_order_relaxed) == kUndecided;
        if (!any) continue;
        // Point ranges of the 9 neighbour columns.
        std::array<int64_t, 9> range_lo, range_hi;
        for (int k = 0; k < 9; ++k) {
          const uint64_t first = cell_keys[c] + offsets[k] - 1, last = first + 2;
          int64_t& p = ptr[k];
          while (p < num_cells && cell_keys[p] < first) ++p;
          int64_t q = p;
          while (q < num_cells && cell_keys[q] <= last) ++q;
          range_lo[k] = cell_start[p];
          range_hi[k] = cell_start[q];
        }
        for (int64_t i = cell_start[c]; i < cell_start[c + 1]; ++i) {
          if (state[i].load(std::memory_order_relaxed) != kUndecided) continue;
          const Eigen::Vector3d pi = pts[i].cast<double>();
          const uint32_t ri = rk[i];
          bool removed = false, blocked = false;
          for (int k = 0; k < 9 && !removed; ++k) {
            for (int64_t j = range_lo[k]; j < range_hi[k]; ++j) {
              if (rk[j] >= ri) continue;  // only earlier points matter (and skips j == i)
              if ((pts[j].cast<double>() - pi).squaredNorm() > r2) continue;
              const uint8_t s = state[j].load(std::memory_order_relaxed);
              if (s == kKept) {
                removed = true;
                break;
              }
              if (s == kUndecided) blocked = true;
            }
          }
          if (removed) {
            state[i].store(kRemoved, std::memory_order_relaxed);
            ++decided;
          } else if (!blocked) {
            state[i].store(kKept, std::memory_order_relaxed);
            ++decided;
          }
        }
      }
      undecided -= decided;
    });
  }
  std::vector<int64_t> kept;  // in cell order: spatially coherent for the later NN queries
  for (int64_t i = 0; i < n; ++i)
    if (state[i].load(std::memory_order_relaxed) == kKept) kept.push_back(entries[i].id);
  return kept;
}

std::vector<Eigen::Vector3f> VoxelDownsample(const std::vector<Eigen::Vector3f>& points,
                                             double voxel_size) {
  CheckArg(voxel_size > 0 && std::isfinite(voxel_size), "VoxelDownsample: voxel size must be > 0");
  Eigen::Vector3d lo = Eigen::Vector3d::Constant(std::numeric_limits<double>::infinity());
  Eigen::Vector3d hi = -lo;
  for (const auto& p : points) {
    if (!Finite(p)) continue;
    lo = lo.cwiseMin(p.cast<double>());
    hi = hi.cwiseMax(p.cast<double>());
  }
  if (!(lo.x() <= hi.x())) return {};
  const Eigen::Vector3d origin = lo - Eigen::Vector3d::Constant(voxel_size * 0.5);
  const Eigen::Vector3d top = hi + Eigen::Vector3d::Constant(voxel_size * 0.5);
  CheckArg(voxel_size * std::numeric_limits<int>::max() >= (top - origin).maxCoeff(),
           "VoxelDownsample: voxel size too small for the extent");
  struct Entry {
    std::array<int, 3> voxel;
    uint32_t id;
  };
  std::vector<Entry> entries;
  entries.reserve(points.size());
  for (size_t i = 0; i < points.size(); ++i) {
    if (!Finite(points[i])) continue;
    const Eigen::Vector3d r = (points[i].cast<double>() - origin) / voxel_size;
    entries.push_back({{static_cast<int>(std::floor(r.x())),
                        static_cast<int>(std::floor(r.y())),
                        static_cast<int>(std::floor(r.z()))},
                       static_cast<uint32_t>(i)});
  }
  std::sort(entries.begin(), entries.end(), [](const Entry& a, const Entry& b) {
    return a.voxel < b.voxel;
  });
  std::vector<Eigen::Vector3f> out;
  for (size_t i = 0; i < entries.size();) {
    Eigen::Vector3d sum = Eigen::Vector3d::Zero();
    size_t j = i;
    for (; j < entries.size() && entries[j].voxel == entries[i].voxel; ++j)
      sum += points[entries[j].id].cast<double>();
    out.push_back((sum / static_cast<double>(j - i)).cast<float>());
    i = j;
  }
  return out;
}

}  // namespace m3vs::eval
