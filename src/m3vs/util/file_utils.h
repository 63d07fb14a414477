// File helpers. Every output is written to a temporary name beside the target and renamed into
// place, so a failure or interruption never leaves a half-written file under the final name.
// Faults (full disk, unwritable folder, kill -9, concurrent writers): docs/reliability.md.
#pragma once

#include <cerrno>
#include <cstdint>
#include <filesystem>
#include <functional>
#include <iosfwd>
#include <string>
#include <vector>

namespace m3vs {

// A temporary path in the same directory as `path`, keeping its extension (so that writers that
// pick a format by extension, like cv::imwrite, still work): "dir/.name.tmp-<pid>-<n>.ext", where
// <n> is a per-process counter mixed with a random per-process tag, unique across processes (and
// pid namespaces sharing a folder) and across threads.
std::filesystem::path TemporaryPathFor(const std::filesystem::path& path);

// True for a file name TemporaryPathFor makes (".name.tmp-<pid>-<n>[.ext]").
bool IsTemporaryName(const std::string& filename);

// Removes every TemporaryPathFor file directly in `dir` (left by a killed process); returns how
// many. Call it only while holding the folder's DirectoryLock: another writer's are live.
int RemoveStaleTemporaries(const std::filesystem::path& dir);

// Calls write(tmp_path), fsyncs the file and renames it to `path`. If anything fails (the writer
// throws, or the data cannot be flushed) the temporary file is removed, `path` is left as it was,
// and an IoError naming `path` and the cause (errno text) is thrown; m3vs::Error thrown by the
// writer propagates unchanged. Creates the parent directory if needed.
void WriteAtomically(const std::filesystem::path& path,
                     const std::function<void(const std::filesystem::path& tmp)>& write);

// Same, for writers that produce a binary stream (written with write(2): every failure, such as
// ENOSPC, is caught with its errno).
void WriteStreamAtomically(const std::filesystem::path& path,
                           const std::function<void(std::ostream& out)>& write);

// Receives bytes; returns how many it took (LibTorch's OutputArchive::save_to(func) form).
using ByteSink = std::function<size_t(const void* data, size_t size)>;

// WriteStreamAtomically for writers that feed a ByteSink and cannot survive its failure:
// LibTorch's archive writer (1.13) writes its end record from a destructor, so a short write (a
// full disk under save_to(filename)) ends in std::terminate. This sink always takes every byte;
// the first failure (errno) is kept and thrown as an IoError once `write` returns.
void WriteBytesAtomically(const std::filesystem::path& path,
                          const std::function<void(const ByteSink& sink)>& write);

// Appends `text` to `path` (created if missing). Throws IoError with the errno text when it
// cannot; a failure may leave part of `text` appended (logs; the trainer trims them on resume).
void AppendToFile(const std::filesystem::path& path, const std::string& text);

// Reads a whole file; throws IoError if it cannot be opened.
std::string ReadFileToString(const std::filesystem::path& path);

// Throws IoError unless `path` is an existing regular file / directory.
void RequireFile(const std::filesystem::path& path);
void RequireDirectory(const std::filesystem::path& path);

// An advisory lock (flock) on DIR/.m3vs.lock, so that two commands never write one output folder
// at once. Held until destruction (or the process's death, kill -9 included: the kernel releases
// it). The file records the holder's pid for the message of whoever is refused.
class DirectoryLock {
 public:
  // Creates `dir` if needed. Throws IoError naming the folder and the holder's pid when another
  // process (or another DirectoryLock in this one) holds it; `what` names the command.
  DirectoryLock(const std::filesystem::path& dir, const std::string& what);
  ~DirectoryLock();
  DirectoryLock(const DirectoryLock&) = delete;
  DirectoryLock& operator=(const DirectoryLock&) = delete;
  const std::filesystem::path& path() const { return path_; }

 private:
  std::filesystem::path path_;
  int fd_ = -1;
};

// Fault injection for tests (docs/reliability.md "Faults"). While set, every write whose target's
// file name contains `name_contains` fails as a full disk does. With after_bytes = 0 and ENOSPC
// (the default) the temporary file of WriteAtomically / WriteStreamAtomically is made a symlink
// to /dev/full, so the writer's writes get the kernel's ENOSPC; otherwise WriteStreamAtomically
// and AppendToFile write `after_bytes` bytes and then fail with `error` (as write(2) would).
// M3VS_WRITE_FAULT=NAME in the environment sets {NAME} at start-up (command-line tests).
struct WriteFault {
  std::string name_contains;  // empty: no fault
  int64_t after_bytes = 0;
  int error = ENOSPC;
};
void SetWriteFaultForTesting(const WriteFault& fault);

}  // namespace m3vs
