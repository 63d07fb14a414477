#include "m3vs/util/errors.h"

namespace m3vs {

IoError::IoError(const std::filesystem::path& path, const std::string& cause)
    : Error(path.string() + ": " + cause), path_(path) {}

FormatError::FormatError(const std::filesystem::path& path, int line, const std::string& expected)
    : FormatError(
          path,
          path.string() + (line > 0 ? ":" + std::to_string(line) : std::string()) + ": " + expected,
          line) {}

FormatError::FormatError(const std::filesystem::path& path, const std::string& message, int line)
    : Error(message), path_(path), line_(line) {}

FormatError FormatError::AtOffset(const std::filesystem::path& path,
                                  long long offset,
                                  const std::string& expected) {
  return FormatError(
      path, path.string() + " (byte " + std::to_string(offset) + "): " + expected, 0);
}

}  // namespace m3vs
