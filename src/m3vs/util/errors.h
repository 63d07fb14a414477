// Typed errors. The library throws these (never aborts); the CLI's main prints what() and exits
// non-zero. Messages carry the cause and, for files, the path and line.
#pragma once

#include <filesystem>
#include <stdexcept>
#include <string>

namespace m3vs {

// Base of every m3vs error.
class Error : public std::runtime_error {
 public:
  explicit Error(const std::string& message) : std::runtime_error(message) {}
};

// A caller passed a value outside its documented domain (option out of range, bad shape...).
class InvalidArgument : public Error {
 public:
  explicit InvalidArgument(const std::string& message) : Error(message) {}
};

// A file or directory could not be opened, read, written or renamed.
class IoError : public Error {
 public:
  IoError(const std::filesystem::path& path, const std::string& cause);
  const std::filesystem::path& path() const { return path_; }

 private:
  std::filesystem::path path_;
};

// A file was read but its content is malformed. `line` is 1-based; 0 means "not a text line"
// (binary formats), in which case `offset` (bytes) may locate the problem.
class FormatError : public Error {
 public:
  FormatError(const std::filesystem::path& path, int line, const std::string& expected);
  static FormatError AtOffset(const std::filesystem::path& path,
                              long long offset,
                              const std::string& expected);
  const std::filesystem::path& path() const { return path_; }
  int line() const { return line_; }

 private:
  FormatError(const std::filesystem::path& path, const std::string& message, int line);
  std::filesystem::path path_;
  int line_ = 0;
};

// A dataset or scan folder is inconsistent (missing views, mismatched sizes...).
class DataError : public Error {
 public:
  explicit DataError(const std::string& message) : Error(message) {}
};

// A checkpoint or state dict does not match the model or is corrupt.
class CheckpointError : public Error {
 public:
  explicit CheckpointError(const std::string& message) : Error(message) {}
};

// Throws InvalidArgument(message) unless `condition` holds. Used by Options::Check().
inline void CheckArg(bool condition, const std::string& message) {
  if (!condition) throw InvalidArgument(message);
}

}  // namespace m3vs
