// A caching allocator for LibTorch's large CPU tensors.
//
// Every training step and every inferred view allocates the same large tensors again. Served by
// the system allocator, each is a fresh mmap whose pages fault in on first touch (0.4-1.2 s/GiB
// on a VM); served from a never-trimmed glibc heap, the heap fragments and holds up to twice the
// live memory. This allocator maps large blocks in segments of at least 512 MiB, keeps freed
// blocks, serves a request from the first free block that holds it (oldest segment first, then
// by address; splitting off the rest) and merges neighbouring free blocks. After the first step
// no large block faults in, and the mapped memory stays near the live peak (1.1x at DTU size in
// fp32, against 3.4x for the glibc heap). Small blocks go to malloc.
#pragma once

#include <c10/core/Allocator.h>

#include <cstdint>
#include <memory>
#include <string>

namespace m3vs {

struct CpuAllocatorOptions {
  // Requests of at least this many bytes are cached; smaller ones go to malloc.
  int64_t min_cached_bytes = 1 << 20;
  // A fresh mapping is at least this large (rounded to 2 MiB); its rest serves later requests.
  // Pages never touched cost no memory.
  // 512 MiB mapped least in replayed traces (256: up to 1.8x more; 1024: more again).
  int64_t segment_bytes = int64_t{512} << 20;
  // Free bytes kept mapped at most; beyond it, wholly free segments are unmapped, least
  // recently freed first. < 0: no limit (the mapped memory is bounded by the workload's own
  // high-water mark; EmptyCache() returns it).
  int64_t max_cached_bytes = -1;
  // If set, every large allocation and free is appended to this file, one line each:
  // "A <address> <bytes> hit|miss" and "F <address> <bytes>" (tools/alloc_replay.py replays a
  // trace under other placement rules). An unwritable path throws IoError.
  std::string trace_path;

  void Check() const;
  std::string ToString() const;
};

struct CpuAllocatorStats {
  int64_t live_bytes = 0;         // large blocks in use
  int64_t mapped_bytes = 0;       // segments mapped: live + free
  int64_t peak_live_bytes = 0;    // since construction or ResetPeak
  int64_t peak_mapped_bytes = 0;  // since construction or ResetPeak
  int64_t hits = 0;               // large requests served from free blocks
  int64_t misses = 0;             // large requests that mapped a segment
  int64_t unmapped = 0;           // segments returned to the kernel

  int64_t cached_bytes() const { return mapped_bytes - live_bytes; }
  std::string ToString() const;
};

class CachingCpuAllocator final : public c10::Allocator {
 public:
  explicit CachingCpuAllocator(const CpuAllocatorOptions& options = {});
  // Unmaps its segments; its large blocks must all be freed by then (a block of a destroyed
  // allocator would be handed to free() and corrupt the heap).
  ~CachingCpuAllocator() override;

  // LibTorch 1.13 declares allocate() const, 2.3 and later non-const with a pure copy_data().
  // Both are declared without `override` so that whichever the base has is overridden.
  c10::DataPtr allocate(size_t bytes) const;  // NOLINT(modernize-use-override)
  c10::DataPtr allocate(size_t bytes);        // NOLINT(modernize-use-override)
  void copy_data(void* dest, const void* src, size_t count) const;  // NOLINT
  // ideep (oneDNN) allocates through raw_allocate(), which needs this.
  c10::DeleterFnPtr raw_deleter() const override;

  CpuAllocatorStats Stats() const;
  void ResetPeak();
  // Unmaps every wholly free segment.
  void EmptyCache();
  const CpuAllocatorOptions& options() const { return options_; }

 private:
  struct State;
  c10::DataPtr Allocate(size_t bytes) const;
  // The shared deleter (the raw interface has one for every block): looks the block up in each
  // allocator, else frees it as a small block.
  static void Free(void* ptr);
  // Small blocks' DataPtr deleter: straight to free(), without the registry lock and lookups.
  static void FreeSmall(void* ptr);

  CpuAllocatorOptions options_;
  std::unique_ptr<State> state_;
};

// Makes a process-wide CachingCpuAllocator LibTorch's CPU allocator. Call once at startup,
// before large tensors exist (earlier tensors keep their own deleter and are freed correctly).
// Returns false, and changes nothing, when one is already installed with other options.
bool InstallCachingCpuAllocator(const CpuAllocatorOptions& options = {});
// The installed allocator, or nullptr.
CachingCpuAllocator* InstalledCpuAllocator();

}  // namespace m3vs
