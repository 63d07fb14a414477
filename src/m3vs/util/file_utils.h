// File helpers. Every output is written to a temporary name beside the target and renamed into
// place, so a failure or interruption never leaves a half-written file under the final name.
#pragma once

#include <filesystem>
#include <functional>
#include <iosfwd>
#include <string>
#include <vector>

namespace m3vs {

// A temporary path in the same directory as `path`, keeping its extension (so that writers that
// pick a format by extension, like cv::imwrite, still work): "dir/.name.tmp-<pid>-<n>.ext".
std::filesystem::path TemporaryPathFor(const std::filesystem::path& path);

// Calls write(tmp_path) and renames tmp_path to `path`. If write throws, the temporary file is
// removed and the exception propagates. Creates the parent directory if needed.
void WriteAtomically(const std::filesystem::path& path,
                     const std::function<void(const std::filesystem::path& tmp)>& write);

// Same, for writers that produce a binary stream.
void WriteStreamAtomically(const std::filesystem::path& path,
                           const std::function<void(std::ostream& out)>& write);

// Reads a whole file; throws IoError if it cannot be opened.
std::string ReadFileToString(const std::filesystem::path& path);

// Throws IoError unless `path` is an existing regular file / directory.
void RequireFile(const std::filesystem::path& path);
void RequireDirectory(const std::filesystem::path& path);

}  // namespace m3vs
