#include "m3vs/util/file_utils.h"

#include <fcntl.h>
#include <sys/file.h>
#include <sys/stat.h>
#include <unistd.h>

#include <atomic>
#include <cerrno>
#include <cstdlib>
#include <cstring>
#include <fstream>
#include <mutex>
#include <optional>
#include <ostream>
#include <random>
#include <regex>
#include <sstream>
#include <streambuf>

#include "m3vs/util/errors.h"

namespace m3vs {

namespace fs = std::filesystem;

namespace {

std::string ErrnoText(int err) { return err != 0 ? std::strerror(err) : "unknown error"; }

// The fault of SetWriteFaultForTesting (or M3VS_WRITE_FAULT), if it applies to `path`.
std::mutex g_fault_mutex;
std::optional<WriteFault> g_fault;

std::optional<WriteFault>& FaultLocked() {
  static bool from_env = [] {
    if (const char* name = std::getenv("M3VS_WRITE_FAULT"); name && *name) {
      WriteFault f;
      f.name_contains = name;
      g_fault = f;
    }
    return true;
  }();
  (void)from_env;
  return g_fault;
}

std::optional<WriteFault> FaultFor(const fs::path& path) {
  std::lock_guard<std::mutex> lock(g_fault_mutex);
  const auto& f = FaultLocked();
  if (!f || f->name_contains.empty()) return std::nullopt;
  if (path.filename().string().find(f->name_contains) == std::string::npos) return std::nullopt;
  return f;
}

// Writes all of [data, data + n) to fd, honouring an injected fault's byte budget. Returns 0 or
// the errno of the failure.
int WriteAll(int fd, const char* data, size_t n, std::optional<WriteFault>* fault) {
  while (n > 0) {
    size_t chunk = n;
    if (*fault) {
      if ((*fault)->after_bytes <= 0) return (*fault)->error;
      chunk = std::min<size_t>(chunk, static_cast<size_t>((*fault)->after_bytes));
    }
    const ssize_t w = ::write(fd, data, chunk);
    if (w < 0) {
      if (errno == EINTR) continue;
      return errno;
    }
    if (*fault) (*fault)->after_bytes -= w;
    data += w;
    n -= static_cast<size_t>(w);
  }
  return 0;
}

// An ostream buffer over a file descriptor that keeps the errno of the first failed write.
class FdStreamBuf : public std::streambuf {
 public:
  FdStreamBuf(int fd, std::optional<WriteFault> fault) : fd_(fd), fault_(std::move(fault)) {
    setp(buffer_, buffer_ + sizeof(buffer_));
  }
  int error() const { return error_; }

 protected:
  int_type overflow(int_type c) override {
    if (Drain() != 0) return traits_type::eof();
    if (!traits_type::eq_int_type(c, traits_type::eof())) {
      *pptr() = traits_type::to_char_type(c);
      pbump(1);
    }
    return traits_type::not_eof(c);
  }
  int sync() override { return Drain() == 0 ? 0 : -1; }

 private:
  int Drain() {
    if (error_ == 0 && pptr() > pbase()) error_ = WriteAll(fd_, pbase(), pptr() - pbase(), &fault_);
    setp(buffer_, buffer_ + sizeof(buffer_));
    return error_;
  }
  int fd_;
  std::optional<WriteFault> fault_;
  int error_ = 0;
  char buffer_[1 << 16];
};

// Closes a descriptor on scope exit unless released.
struct Fd {
  int fd = -1;
  ~Fd() {
    if (fd >= 0) ::close(fd);
  }
  int Close() {
    const int r = ::close(fd);
    fd = -1;
    return r == 0 ? 0 : errno;
  }
};

int FsyncPath(const fs::path& path, int flags) {
  Fd f{::open(path.c_str(), flags | O_CLOEXEC)};
  if (f.fd < 0) return errno;
  if (::fsync(f.fd) != 0 && errno != EINVAL) return errno;  // EINVAL: no fsync (pipes, ...)
  return f.Close();
}

std::string FirstLine(const std::string& s) { return s.substr(0, s.find('\n')); }

void WriteAtomicallyImpl(const fs::path& path,
                         const std::function<void(const fs::path& tmp)>& write,
                         bool path_writer) {
  std::error_code ec;
  if (!path.parent_path().empty()) {
    fs::create_directories(path.parent_path(), ec);
    if (ec) throw IoError(path.parent_path(), "cannot create directory: " + ec.message());
  }
  const fs::path tmp = TemporaryPathFor(path);
  if (path_writer && FaultFor(path)) fs::create_symlink("/dev/full", tmp);
  const auto fail = [&](const std::string& cause) {
    fs::remove(tmp, ec);
    throw IoError(path, cause);
  };
  errno = 0;
  try {
    write(tmp);
  } catch (const Error&) {
    fs::remove(tmp, ec);
    throw;
  } catch (const std::exception& e) {
    // Other libraries' errors (LibTorch's c10::Error, OpenCV's): the first line of the message
    // and errno, which the failed write(2) or open(2) left (best effort: nothing resets it).
    const int err = errno;
    std::string cause = "cannot write: " + FirstLine(e.what());
    if (err != 0 && cause.find(std::strerror(err)) == std::string::npos)
      cause += " (" + ErrnoText(err) + ")";
    fail(cause);
  }
  struct stat st {};
  if (::lstat(tmp.c_str(), &st) != 0) fail("writer produced no file");
  // A symlink or device under the temporary name is never renamed over the target.
  if (!S_ISREG(st.st_mode)) fail("the temporary file " + tmp.string() + " is not a regular file");
  // Flushing here also reports the errors a file system defers to fsync (NFS, quotas).
  if (path_writer) {
    if (const int err = FsyncPath(tmp, O_RDONLY)) fail("cannot flush to disk: " + ErrnoText(err));
  }
  if (::rename(tmp.c_str(), path.c_str()) != 0) {
    const int err = errno;
    fail("cannot rename " + tmp.filename().string() + " into place: " + ErrnoText(err));
  }
  // Best effort: makes the rename durable (a kill -9 needs no more than the rename itself).
  FsyncPath(path.parent_path().empty() ? fs::path(".") : path.parent_path(), O_RDONLY);
}

}  // namespace

fs::path TemporaryPathFor(const fs::path& path) {
  static std::atomic<uint64_t> counter{0};
  static const unsigned tag = std::random_device{}();
  char suffix[64];
  std::snprintf(suffix,
                sizeof(suffix),
                ".tmp-%ld-%08x-%llu",
                static_cast<long>(getpid()),
                tag,
                static_cast<unsigned long long>(counter++));
  const std::string name = "." + path.stem().string() + suffix + path.extension().string();
  return path.parent_path() / name;
}

bool IsTemporaryName(const std::string& filename) {
  // Also the older ".name.tmp-<pid>-<n>.ext" form.
  static const std::regex pattern(R"(^\..*\.tmp-[0-9]+-[0-9a-f]+(-[0-9]+)?(\.[^.]*)?$)");
  return std::regex_match(filename, pattern);
}

int RemoveStaleTemporaries(const fs::path& dir) {
  std::error_code ec;
  int removed = 0;
  if (!fs::is_directory(dir, ec)) return 0;
  for (const auto& e : fs::directory_iterator(dir, ec)) {
    if (IsTemporaryName(e.path().filename().string()) && fs::remove(e.path(), ec)) ++removed;
  }
  return removed;
}

void WriteAtomically(const fs::path& path, const std::function<void(const fs::path& tmp)>& write) {
  WriteAtomicallyImpl(path, write, /*path_writer=*/true);
}

void WriteStreamAtomically(const fs::path& path, const std::function<void(std::ostream&)>& write) {
  WriteAtomicallyImpl(
      path,
      [&](const fs::path& tmp) {
        std::optional<WriteFault> fault = FaultFor(path);
        if (fault && fault->after_bytes == 0 && fault->error == ENOSPC && fs::exists("/dev/full")) {
          fs::create_symlink("/dev/full", tmp);  // the kernel's own ENOSPC
          fault.reset();
        }
        Fd f{::open(tmp.c_str(), O_WRONLY | O_CREAT | O_TRUNC | O_CLOEXEC, 0666)};
        if (f.fd < 0) {
          const int err = errno;
          throw IoError(path,
                        "cannot create the temporary file " + tmp.filename().string() + ": " +
                            ErrnoText(err));
        }
        FdStreamBuf buf(f.fd, fault);
        std::ostream out(&buf);
        write(out);
        out.flush();
        if (buf.error() != 0) throw IoError(path, "cannot write: " + ErrnoText(buf.error()));
        if (!out) throw IoError(path, "write failed");
        if (::fsync(f.fd) != 0 && errno != EINVAL) {
          const int err = errno;
          throw IoError(path, "cannot flush to disk: " + ErrnoText(err));
        }
        if (const int err = f.Close()) throw IoError(path, "cannot close: " + ErrnoText(err));
      },
      /*path_writer=*/false);
}

void WriteBytesAtomically(const fs::path& path, const std::function<void(const ByteSink&)>& write) {
  WriteStreamAtomically(path, [&](std::ostream& out) {
    write([&](const void* data, size_t size) -> size_t {
      out.write(static_cast<const char*>(data), static_cast<std::streamsize>(size));
      return size;  // even after a failure: FdStreamBuf keeps its errno
    });
  });
}

void AppendToFile(const fs::path& path, const std::string& text) {
  Fd f{::open(path.c_str(), O_WRONLY | O_CREAT | O_APPEND | O_CLOEXEC, 0666)};
  if (f.fd < 0) {
    const int err = errno;
    throw IoError(path, "cannot open for appending: " + ErrnoText(err));
  }
  std::optional<WriteFault> fault = FaultFor(path);
  if (const int err = WriteAll(f.fd, text.data(), text.size(), &fault))
    throw IoError(path, "cannot append: " + ErrnoText(err));
  if (const int err = f.Close()) throw IoError(path, "cannot close: " + ErrnoText(err));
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

DirectoryLock::DirectoryLock(const fs::path& dir, const std::string& what)
    : path_(dir / ".m3vs.lock") {
  std::error_code ec;
  fs::create_directories(dir, ec);
  if (ec) throw IoError(dir, "cannot create directory: " + ec.message());
  fd_ = ::open(path_.c_str(), O_RDWR | O_CREAT | O_CLOEXEC, 0666);
  if (fd_ < 0) {
    const int err = errno;
    throw IoError(path_, "cannot open the folder's lock file: " + ErrnoText(err));
  }
  if (::flock(fd_, LOCK_EX | LOCK_NB) != 0) {
    const int err = errno;
    char holder[32] = {0};
    const ssize_t n = ::pread(fd_, holder, sizeof(holder) - 1, 0);
    ::close(fd_);
    fd_ = -1;
    if (err != EWOULDBLOCK) throw IoError(path_, "cannot lock: " + ErrnoText(err));
    std::string pid = n > 0 ? FirstLine(holder) : std::string();
    throw IoError(dir,
                  "another process (pid " + (pid.empty() ? std::string("unknown") : pid) +
                      ") is writing to this folder (it holds " + path_.filename().string() + "); " +
                      what +
                      " needs it alone: wait for it, stop it, or choose another "
                      "output folder");
  }
  const std::string pid = std::to_string(getpid()) + "\n";
  if (::ftruncate(fd_, 0) != 0 || ::pwrite(fd_, pid.data(), pid.size(), 0) < 0) {
    // The lock is held; only the holder's pid in the message of others is lost.
  }
}

DirectoryLock::~DirectoryLock() {
  if (fd_ >= 0) ::close(fd_);  // releases the flock
}

void SetWriteFaultForTesting(const WriteFault& fault) {
  std::lock_guard<std::mutex> lock(g_fault_mutex);
  FaultLocked() = fault;
}

}  // namespace m3vs
