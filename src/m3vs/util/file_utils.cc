#include "m3vs/util/file_utils.h"

#include <unistd.h>

#include <atomic>
#include <fstream>
#include <sstream>

#include "m3vs/util/errors.h"

namespace m3vs {

namespace fs = std::filesystem;

fs::path TemporaryPathFor(const fs::path& path) {
  static std::atomic<int> counter{0};
  const std::string name = "." + path.stem().string() + ".tmp-" + std::to_string(getpid()) + "-" +
                           std::to_string(counter++) + path.extension().string();
  return path.parent_path() / name;
}

void WriteAtomically(const fs::path& path, const std::function<void(const fs::path& tmp)>& write) {
  std::error_code ec;
  if (!path.parent_path().empty()) {
    fs::create_directories(path.parent_path(), ec);
    if (ec) throw IoError(path.parent_path(), "cannot create directory: " + ec.message());
  }
  const fs::path tmp = TemporaryPathFor(path);
  try {
    write(tmp);
  } catch (...) {
    fs::remove(tmp, ec);
    throw;
  }
  if (!fs::exists(tmp)) throw IoError(path, "writer produced no file");
  fs::rename(tmp, path, ec);
  if (ec) {
    fs::remove(tmp, ec);
    throw IoError(path, "cannot rename temporary file into place");
  }
}

void WriteStreamAtomically(const fs::path& path, const std::function<void(std::ostream&)>& write) {
  WriteAtomically(path, [&](const fs::path& tmp) {
    std::ofstream out(tmp, std::ios::binary | std::ios::trunc);
    if (!out) throw IoError(tmp, "cannot open for writing");
    write(out);
    out.flush();
    if (!out) throw IoError(path, "write failed (disk full?)");
  });
}

std::string ReadFileToString(const fs::path& path) {
  std::ifstream in(path, std::ios::binary);
  if (!in) throw IoError(path, fs::exists(path) ? "cannot open for reading" : "no such file");
  std::ostringstream ss;
  ss << in.rdbuf();
  return ss.str();
}

void RequireFile(const fs::path& path) {
  if (!fs::is_regular_file(path)) throw IoError(path, "no such file");
}

void RequireDirectory(const fs::path& path) {
  if (!fs::is_directory(path)) throw IoError(path, "no such directory");
}

}  // namespace m3vs
