// Shared helpers of the libFuzzer harnesses (fuzz/fuzz_*.cc). A harness feeds its input to one
// m3vs parser and catches only m3vs's typed errors (m3vs::Error): anything else that escapes
// (std::bad_alloc, std::length_error, ...), a crash, a sanitizer report, a hang or an allocation
// above -malloc_limit_mb is a finding.
#pragma once

#include <unistd.h>

#include <cstddef>
#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <string>

#include "m3vs/util/errors.h"

namespace m3vs::fuzz {

// The file-based parsers read a scratch file of this process: DIR/m3vs-fuzz-<pid>-<tag><ext>
// (one per process, so parallel libFuzzer jobs and harnesses never share one), DIR = /dev/shm
// (tmpfs) when it exists, else /tmp. tmpfs matters: rewriting a file on ext4 mounted with
// `discard` costs ~2.4 ms (it frees and discards the blocks each time), 250x the ~10 us on tmpfs,
// and held the file-based harnesses to ~270 exec/s. M3VS_FUZZ_TMPDIR overrides DIR.
inline std::filesystem::path ScratchPath(const std::string& tag, const std::string& ext) {
  std::filesystem::path dir = "/tmp";
  std::error_code ec;
  if (const char* env = std::getenv("M3VS_FUZZ_TMPDIR")) {
    dir = env;
  } else if (std::filesystem::is_directory("/dev/shm", ec) && ::access("/dev/shm", W_OK) == 0) {
    dir = "/dev/shm";
  }
  return dir / ("m3vs-fuzz-" + std::to_string(::getpid()) + "-" + tag + ext);
}

// The input's bytes as the scratch file, for one call: written (truncated) by the constructor,
// removed by the destructor. Aborts when it cannot write: a harness that cannot write its
// scratch file must not report "no finding".
class ScratchFile {
 public:
  ScratchFile(const std::string& tag, const std::string& ext, const uint8_t* data, size_t size)
      : path_(ScratchPath(tag, ext)) {
    FILE* f = std::fopen(path_.c_str(), "wb");
    if (f == nullptr || (size > 0 && std::fwrite(data, 1, size, f) != size) ||
        std::fclose(f) != 0) {
      std::perror(path_.c_str());
      std::abort();
    }
  }
  ~ScratchFile() {
    std::error_code ignored;
    std::filesystem::remove(path_, ignored);
  }
  ScratchFile(const ScratchFile&) = delete;
  ScratchFile& operator=(const ScratchFile&) = delete;
  const std::filesystem::path& path() const { return path_; }

 private:
  std::filesystem::path path_;
};

// With M3VS_FUZZ_VERBOSE=1 in the environment, prints each typed error a harness caught (to see
// how a regression or hostile file was refused: M3VS_FUZZ_VERBOSE=1 build-fuzz/fuzz/fuzz_ply F).
inline void Report(const m3vs::Error& e) {
  static const bool verbose = std::getenv("M3VS_FUZZ_VERBOSE") != nullptr;
  if (verbose) std::fprintf(stderr, "m3vs::Error: %s\n", e.what());
}

inline std::string AsString(const uint8_t* data, size_t size) {
  return std::string(reinterpret_cast<const char*>(data), size);
}

}  // namespace m3vs::fuzz
