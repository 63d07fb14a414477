#include "m3vs/util/cpu_allocator.h"

#include <c10/core/CPUAllocator.h>
#include <c10/util/Exception.h>
#include <sys/mman.h>

#include <algorithm>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <map>
#include <mutex>
#include <sstream>
#include <unordered_map>
#include <utility>
#include <vector>

#include "m3vs/util/errors.h"

namespace m3vs {
namespace {

constexpr size_t kHugePage = size_t{2} << 20;  // blocks are 2 MiB multiples, 2 MiB aligned
constexpr size_t kSmallAlignment = 64;         // c10::gAlignment on x86

size_t RoundUp(size_t n, size_t to) { return (n + to - 1) / to * to; }

// Maps `bytes` (a kHugePage multiple) at a kHugePage boundary, where THP in "always" mode can
// back it.
void* MapBlock(size_t bytes) {
  const size_t span = bytes + kHugePage;
  void* raw = mmap(nullptr, span, PROT_READ | PROT_WRITE, MAP_PRIVATE | MAP_ANONYMOUS, -1, 0);
  if (raw == MAP_FAILED) return nullptr;
  const auto base = reinterpret_cast<uintptr_t>(raw);
  const uintptr_t aligned = RoundUp(base, kHugePage);
  if (aligned > base) munmap(raw, aligned - base);
  const uintptr_t end = aligned + bytes;
  if (base + span > end) munmap(reinterpret_cast<void*>(end), base + span - end);
  // No MADV_HUGEPAGE: with THP defrag in "madvise" mode (Debian's default) first touch of a
  // madvised block measured 8x slower here (2.99 s/GiB against 0.36 s/GiB).
  return reinterpret_cast<void*>(aligned);
}

// Every allocator that may own a block; the shared deleter asks each in turn. Never destroyed:
// tensors freed by static destructors at exit still call the deleter.
std::mutex& RegistryMutex() {
  static auto* m = new std::mutex;
  return *m;
}
std::vector<CachingCpuAllocator*>& Registry() {
  static auto* r = new std::vector<CachingCpuAllocator*>;
  return *r;
}

}  // namespace

void CpuAllocatorOptions::Check() const {
  CheckArg(min_cached_bytes >= 1, "CpuAllocatorOptions.min_cached_bytes must be >= 1");
  CheckArg(segment_bytes >= 0, "CpuAllocatorOptions.segment_bytes must be >= 0");
}

std::string CpuAllocatorOptions::ToString() const {
  std::ostringstream os;
  os << "min_cached_bytes=" << min_cached_bytes << " segment_bytes=" << segment_bytes
     << " max_cached_bytes=" << max_cached_bytes;
  if (!trace_path.empty()) os << " trace_path=" << trace_path;
  return os.str();
}

std::string CpuAllocatorStats::ToString() const {
  std::ostringstream os;
  os << "live=" << live_bytes << " mapped=" << mapped_bytes << " peak_live=" << peak_live_bytes
     << " peak_mapped=" << peak_mapped_bytes << " hits=" << hits << " misses=" << misses
     << " unmapped=" << unmapped;
  return os.str();
}

// Segments are split into blocks that tile them in address order; free neighbours are merged.
// A request takes the first free block that holds it, oldest segment first and lowest address
// within it (address-ordered first fit): replayed allocation traces of inference and training
// mapped up to 1.8x less than with best fit, which scattered long-lived blocks over the holes.
struct CachingCpuAllocator::State {
  struct Block {
    char* ptr;
    size_t size;
    bool free;
    uint64_t segment;  // sequence number of its segment: order of the first-fit search
    uint64_t freed_at;
    Block* prev;  // address-order neighbours within the segment
    Block* next;
  };
  using FreeKey = std::pair<uint64_t, char*>;  // (segment, address)

  mutable std::mutex mutex;
  std::FILE* trace = nullptr;  // line-buffered: the installed allocator is never destroyed
  std::unordered_map<void*, Block*> live;
  std::map<FreeKey, Block*> free_blocks;
  uint64_t clock = 0;
  uint64_t segments = 0;
  CpuAllocatorStats stats;

  ~State() {
    if (trace) std::fclose(trace);
    for (auto& [key, b] : free_blocks) delete b;
    for (auto& [ptr, b] : live) delete b;
  }

  void NotePeak() {
    stats.peak_live_bytes = std::max(stats.peak_live_bytes, stats.live_bytes);
    stats.peak_mapped_bytes = std::max(stats.peak_mapped_bytes, stats.mapped_bytes);
  }
  void InsertFree(Block* b) { free_blocks.emplace(FreeKey{b->segment, b->ptr}, b); }
  void EraseFree(Block* b) { free_blocks.erase(FreeKey{b->segment, b->ptr}); }

  // The first free block of at least `need` bytes, or nullptr. Linear in the free blocks, which
  // are few (tens): the blocks are large and neighbours merge.
  Block* FirstFit(size_t need) const {
    for (const auto& [key, b] : free_blocks) {
      if (b->size >= need) return b;
    }
    return nullptr;
  }

  // Takes `need` bytes from the front of free block b; the rest stays free.
  Block* Take(Block* b, size_t need) {
    EraseFree(b);
    if (b->size > need) {
      auto* rest =
          new Block{b->ptr + need, b->size - need, true, b->segment, b->freed_at, b, b->next};
      if (b->next) b->next->prev = rest;
      b->next = rest;
      b->size = need;
      InsertFree(rest);
    }
    b->free = false;
    return b;
  }

  // Marks b free and merges it with free neighbours; returns the merged block.
  Block* Release(Block* b) {
    b->free = true;
    b->freed_at = ++clock;
    for (Block* n = b->next; n && n->free; n = b->next) {
      EraseFree(n);
      b->size += n->size;
      b->next = n->next;
      if (n->next) n->next->prev = b;
      delete n;
    }
    for (Block* p = b->prev; p && p->free; p = b->prev) {
      EraseFree(p);
      p->size += b->size;
      p->next = b->next;
      if (b->next) b->next->prev = p;
      p->freed_at = b->freed_at;
      delete b;
      b = p;
    }
    InsertFree(b);
    return b;
  }

  // Unmaps wholly free segments, least recently freed first, until at most `limit` free bytes
  // stay mapped.
  void Trim(int64_t limit) {
    while (stats.cached_bytes() > limit) {
      Block* oldest = nullptr;
      for (auto& [key, b] : free_blocks) {
        if (!b->prev && !b->next && (!oldest || b->freed_at < oldest->freed_at)) oldest = b;
      }
      if (!oldest) return;
      EraseFree(oldest);
      munmap(oldest->ptr, oldest->size);
      stats.mapped_bytes -= static_cast<int64_t>(oldest->size);
      ++stats.unmapped;
      delete oldest;
    }
  }
};

CachingCpuAllocator::CachingCpuAllocator(const CpuAllocatorOptions& options)
    : options_(options), state_(std::make_unique<State>()) {
  options_.Check();
  if (!options_.trace_path.empty()) {
    state_->trace = std::fopen(options_.trace_path.c_str(), "w");
    if (!state_->trace) throw IoError(options_.trace_path, "cannot write the allocation trace");
    std::setvbuf(state_->trace, nullptr, _IOLBF, 0);
  }
  std::lock_guard<std::mutex> lock(RegistryMutex());
  Registry().push_back(this);
}

CachingCpuAllocator::~CachingCpuAllocator() {
  {
    std::lock_guard<std::mutex> lock(RegistryMutex());
    auto& r = Registry();
    r.erase(std::remove(r.begin(), r.end(), this), r.end());
  }
  EmptyCache();
}

c10::DataPtr CachingCpuAllocator::allocate(size_t bytes) const { return Allocate(bytes); }
c10::DataPtr CachingCpuAllocator::allocate(size_t bytes) { return Allocate(bytes); }

void CachingCpuAllocator::copy_data(void* dest, const void* src, size_t count) const {
  if (count > 0) std::memcpy(dest, src, count);
}

c10::DeleterFnPtr CachingCpuAllocator::raw_deleter() const { return &CachingCpuAllocator::Free; }

c10::DataPtr CachingCpuAllocator::Allocate(size_t bytes) const {
  const c10::Device cpu(c10::DeviceType::CPU);
  if (bytes == 0) return c10::DataPtr(nullptr, nullptr, &Free, cpu);
  if (bytes < static_cast<size_t>(options_.min_cached_bytes)) {
    void* p = nullptr;
    TORCH_CHECK(posix_memalign(&p, kSmallAlignment, bytes) == 0,
                "CachingCpuAllocator: cannot ",
                "allocate ",
                bytes,
                " bytes");
    return c10::DataPtr(p, p, &FreeSmall, cpu);
  }
  const size_t need = RoundUp(bytes, kHugePage);
  State& s = *state_;
  std::lock_guard<std::mutex> lock(s.mutex);
  State::Block* block = s.FirstFit(need);
  const bool hit = block != nullptr;
  if (hit) {
    block = s.Take(block, need);
    ++s.stats.hits;
  } else {
    const size_t span =
        std::max(need, RoundUp(static_cast<size_t>(options_.segment_bytes), kHugePage));
    void* p = MapBlock(span);
    if (!p) {  // give the free segments back and try once more before failing
      s.Trim(0);
      p = MapBlock(span);
    }
    TORCH_CHECK(p, "CachingCpuAllocator: cannot map ", span, " bytes: ", std::strerror(errno));
    auto* segment =
        new State::Block{static_cast<char*>(p), span, true, ++s.segments, 0, nullptr, nullptr};
    s.InsertFree(segment);
    s.stats.mapped_bytes += static_cast<int64_t>(span);
    block = s.Take(segment, need);
    ++s.stats.misses;
  }
  if (s.trace) {
    std::fprintf(
        s.trace, "A %p %zu %s\n", static_cast<void*>(block->ptr), need, hit ? "hit" : "miss");
  }
  s.live.emplace(block->ptr, block);
  s.stats.live_bytes += static_cast<int64_t>(need);
  s.NotePeak();
  return c10::DataPtr(block->ptr, block->ptr, &Free, cpu);
}

void CachingCpuAllocator::Free(void* ptr) {
  if (!ptr) return;
  std::lock_guard<std::mutex> registry(RegistryMutex());
  for (CachingCpuAllocator* a : Registry()) {
    State& s = *a->state_;
    std::lock_guard<std::mutex> lock(s.mutex);
    auto it = s.live.find(ptr);
    if (it == s.live.end()) continue;
    State::Block* b = it->second;
    s.live.erase(it);
    if (s.trace) std::fprintf(s.trace, "F %p %zu\n", ptr, b->size);
    s.stats.live_bytes -= static_cast<int64_t>(b->size);
    s.Release(b);
    if (a->options_.max_cached_bytes >= 0) s.Trim(a->options_.max_cached_bytes);
    return;
  }
  std::free(ptr);  // a small block
}

void CachingCpuAllocator::FreeSmall(void* ptr) { std::free(ptr); }

CpuAllocatorStats CachingCpuAllocator::Stats() const {
  std::lock_guard<std::mutex> lock(state_->mutex);
  return state_->stats;
}

void CachingCpuAllocator::ResetPeak() {
  std::lock_guard<std::mutex> lock(state_->mutex);
  auto& st = state_->stats;
  st.peak_live_bytes = st.live_bytes;
  st.peak_mapped_bytes = st.mapped_bytes;
}

void CachingCpuAllocator::EmptyCache() {
  std::lock_guard<std::mutex> lock(state_->mutex);
  state_->Trim(0);
}

namespace {
CachingCpuAllocator* g_installed = nullptr;
std::mutex g_install_mutex;  // only taken at install and by InstalledCpuAllocator()
}  // namespace

bool InstallCachingCpuAllocator(const CpuAllocatorOptions& options) {
  std::lock_guard<std::mutex> lock(g_install_mutex);
  if (g_installed) {
    const auto& o = g_installed->options();
    return o.min_cached_bytes == options.min_cached_bytes &&
           o.segment_bytes == options.segment_bytes &&
           o.max_cached_bytes == options.max_cached_bytes && o.trace_path == options.trace_path;
  }
  // Never destroyed: tensors may outlive static destructors.
  g_installed = new CachingCpuAllocator(options);
  c10::SetCPUAllocator(g_installed, /*priority=*/10);
  return true;
}

CachingCpuAllocator* InstalledCpuAllocator() {
  std::lock_guard<std::mutex> lock(g_install_mutex);
  return g_installed;
}

}  // namespace m3vs
