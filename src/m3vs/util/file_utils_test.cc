// Faults of the atomic writers (docs/reliability.md "Faults"): a full disk mid-write, an
// unwritable folder, concurrent writers and the output-folder lock.
#include "m3vs/util/file_utils.h"

#include <gtest/gtest.h>
#include <signal.h>
#include <sys/stat.h>
#include <sys/wait.h>
#include <unistd.h>

#include <cerrno>
#include <cstring>
#include <fstream>
#include <set>
#include <stdexcept>
#include <thread>

#include "m3vs/util/errors.h"

#include "tests/testing.h"

namespace m3vs {
namespace {

namespace fs = std::filesystem;

// Clears the injected fault however a test ends.
struct FaultScope {
  explicit FaultScope(const WriteFault& f) { SetWriteFaultForTesting(f); }
  ~FaultScope() { SetWriteFaultForTesting({}); }
};

std::vector<std::string> Names(const fs::path& dir) {
  std::vector<std::string> names;
  for (const auto& e : fs::directory_iterator(dir)) names.push_back(e.path().filename().string());
  std::sort(names.begin(), names.end());
  return names;
}

std::string Message(const std::function<void()>& f) {
  try {
    f();
  } catch (const IoError& e) {
    return e.what();
  }
  return "(no IoError)";
}

TEST(FileFaults, TemporaryNamesAreUniquePerProcessAndThread) {
  const fs::path target = "/x/ckpt.ckpt";
  std::vector<std::vector<fs::path>> made(4);
  std::vector<std::thread> threads;
  for (auto& m : made) {
    threads.emplace_back([&m, &target] {
      for (int i = 0; i < 500; ++i) m.push_back(TemporaryPathFor(target));
    });
  }
  for (auto& t : threads) t.join();
  std::set<fs::path> all;
  for (const auto& m : made) all.insert(m.begin(), m.end());
  EXPECT_EQ(all.size(), 2000u);
  const std::string name = all.begin()->filename().string();
  EXPECT_EQ(name.rfind(".ckpt.tmp-" + std::to_string(getpid()) + "-", 0), 0u) << name;
  EXPECT_EQ(all.begin()->extension(), ".ckpt");
  EXPECT_TRUE(IsTemporaryName(name));
  EXPECT_TRUE(IsTemporaryName(".metrics.tmp-12-3.json"));  // the older form
  EXPECT_FALSE(IsTemporaryName("step_00000004.ckpt"));
  EXPECT_FALSE(IsTemporaryName(".m3vs.lock"));
  EXPECT_FALSE(IsTemporaryName("a.tmp-1-2.ckpt"));  // not hidden: not ours

  // A child process (its own pid) names the same target differently.
  int fds[2];
  ASSERT_EQ(pipe(fds), 0);
  const pid_t child = fork();
  if (child == 0) {
    const std::string n = TemporaryPathFor(target).string();
    _exit(write(fds[1], n.data(), n.size()) == static_cast<ssize_t>(n.size()) ? 0 : 1);
  }
  close(fds[1]);
  char buf[256] = {0};
  ASSERT_GT(read(fds[0], buf, sizeof(buf) - 1), 0);
  close(fds[0]);
  int status = 0;
  waitpid(child, &status, 0);
  EXPECT_EQ(all.count(fs::path(buf)), 0u) << buf;
  EXPECT_NE(std::string(buf).find("-" + std::to_string(child) + "-"), std::string::npos) << buf;
}

// ENOSPC after 1000 of 200000 bytes: IoError naming the file and the errno text, the previous
// content intact, the temporary file removed.
TEST(FileFaults, FullDiskMidWriteKeepsThePreviousFile) {
  const fs::path dir = testing::CreateTestDir();
  const fs::path target = dir / "depth.pfm";
  WriteStreamAtomically(target, [](std::ostream& o) { o << "previous"; });
  const std::string big(200000, 'x');
  {
    FaultScope fault({"depth.pfm", 1000, ENOSPC});
    const std::string m =
        Message([&] { WriteStreamAtomically(target, [&](std::ostream& o) { o << big; }); });
    EXPECT_NE(m.find(target.string()), std::string::npos) << m;
    EXPECT_NE(m.find(std::strerror(ENOSPC)), std::string::npos) << m;
    // Other files are not affected by the fault.
    WriteStreamAtomically(dir / "other.txt", [&](std::ostream& o) { o << big; });
  }
  EXPECT_EQ(ReadFileToString(target), "previous");
  EXPECT_EQ(Names(dir), (std::vector<std::string>{"depth.pfm", "other.txt"}));
  WriteStreamAtomically(target, [&](std::ostream& o) { o << big; });
  EXPECT_EQ(ReadFileToString(target), big);
}

// Writers that open the temporary path themselves (OpenCV, matio) hit the kernel's ENOSPC of
// /dev/full; one that throws another library's exception becomes an IoError with errno's text,
// one that ignores the failure is still refused (the temporary file is no regular file).
TEST(FileFaults, FullDiskUnderAPathWriterKeepsThePreviousFile) {
  if (!fs::exists("/dev/full")) GTEST_SKIP() << "no /dev/full on this system";
  const fs::path dir = testing::CreateTestDir();
  const fs::path target = dir / "model.ckpt";
  WriteStreamAtomically(target, [](std::ostream& o) { o << "previous"; });
  FaultScope fault({"model.ckpt"});
  const auto checking = [](const fs::path& tmp) {
    std::ofstream out(tmp, std::ios::binary);
    out << std::string(100000, 'w');
    out.flush();
    if (!out) throw std::runtime_error("writer: write failed");
  };
  const std::string m = Message([&] { WriteAtomically(target, checking); });
  EXPECT_NE(m.find(target.string() + ": cannot write: writer: write failed"), std::string::npos)
      << m;
  EXPECT_NE(m.find(std::strerror(ENOSPC)), std::string::npos) << m;
  const auto ignoring = [](const fs::path& tmp) { std::ofstream(tmp) << "lost"; };
  EXPECT_NE(Message([&] { WriteAtomically(target, ignoring); }).find("not a regular file"),
            std::string::npos);
  EXPECT_EQ(ReadFileToString(target), "previous");
  EXPECT_EQ(Names(dir), (std::vector<std::string>{"model.ckpt"}));
}

TEST(FileFaults, AppendFailureNamesTheFile) {
  const fs::path dir = testing::CreateTestDir();
  const fs::path log = dir / "metrics.jsonl";
  AppendToFile(log, "{\"step\":1}\n");
  {
    FaultScope fault({"metrics", 5, EIO});
    const std::string m = Message([&] { AppendToFile(log, "{\"step\":2}\n"); });
    EXPECT_NE(m.find(log.string() + ": cannot append: " + std::strerror(EIO)), std::string::npos)
        << m;
  }
  EXPECT_EQ(ReadFileToString(log), "{\"step\":1}\n{\"ste");  // a partial row, trimmed on resume
}

// An unwritable folder: chmod 555 (root ignores it, so root writes into /sys instead, where
// sysfs refuses new files to everyone).
TEST(FileFaults, UnwritableFolderIsAnIoErrorWithTheCause) {
  const fs::path dir = testing::CreateTestDir();
  fs::path target = dir / "ro" / "cloud.ply";
  if (geteuid() == 0) {
    if (!fs::is_directory("/sys")) GTEST_SKIP() << "root, and no /sys to refuse a file";
    target = "/sys/m3vs-unwritable-probe.ply";
  } else {
    WriteStreamAtomically(target, [](std::ostream& o) { o << "previous"; });
    fs::permissions(dir / "ro", fs::perms(0555));
  }
  const std::string m =
      Message([&] { WriteStreamAtomically(target, [](std::ostream& o) { o << "new"; }); });
  EXPECT_NE(m.find(target.string() + ": cannot create the temporary file"), std::string::npos) << m;
  EXPECT_NE(m.find(std::strerror(EACCES)), std::string::npos) << m;
  if (geteuid() != 0) {
    fs::permissions(dir / "ro", fs::perms(0755));
    EXPECT_EQ(ReadFileToString(target), "previous");
    EXPECT_EQ(Names(dir / "ro"), (std::vector<std::string>{"cloud.ply"}));
  }
}

// Two processes rewriting one file 150 times each, while this one reads it: every read is one
// writer's whole content, never a mix or a prefix, and no temporary file is left.
TEST(FileFaults, ConcurrentWritersNeverInterleave) {
  const fs::path dir = testing::CreateTestDir();
  const fs::path target = dir / "points.ply";
  const std::string a(300000, 'a'), b(200000, 'b');
  WriteStreamAtomically(target, [&](std::ostream& o) { o << a; });
  std::vector<pid_t> children;
  for (const std::string* content : {&a, &b}) {
    const pid_t pid = fork();
    if (pid == 0) {
      try {
        for (int i = 0; i < 150; ++i)
          WriteStreamAtomically(target, [&](std::ostream& o) { o << *content; });
      } catch (...) {
        _exit(1);
      }
      _exit(0);
    }
    children.push_back(pid);
  }
  int reads = 0, bad = 0;
  std::vector<int> status(children.size(), -1);
  for (size_t done = 0; done < children.size(); ++reads) {
    const std::string now = ReadFileToString(target);
    bad += now != a && now != b;
    for (size_t k = 0; k < children.size(); ++k) {
      int st = 0;
      if (status[k] == -1 && waitpid(children[k], &st, WNOHANG) == children[k])
        status[k] = st, ++done;
    }
  }
  for (int s : status) EXPECT_TRUE(WIFEXITED(s) && WEXITSTATUS(s) == 0) << s;
  EXPECT_EQ(bad, 0) << "of " << reads << " reads";
  EXPECT_GT(reads, 0);
  EXPECT_EQ(Names(dir), (std::vector<std::string>{"points.ply"}));
}

TEST(FileFaults, StaleTemporariesAreRemovedAndNothingElse) {
  const fs::path dir = testing::CreateTestDir();
  for (const char* n : {".step_00000004.tmp-99-0a1b2c3d-7.ckpt",
                        ".metrics.tmp-5-2.jsonl",
                        "step_00000004.ckpt",
                        ".m3vs.lock"})
    std::ofstream(dir / n) << "x";
  EXPECT_EQ(RemoveStaleTemporaries(dir), 2);
  EXPECT_EQ(Names(dir), (std::vector<std::string>{".m3vs.lock", "step_00000004.ckpt"}));
  EXPECT_EQ(RemoveStaleTemporaries(dir / "missing"), 0);
}

// The output-folder lock: a second holder fails fast naming the first one's pid, in this process
// and in another; a kill -9 of the holder releases it.
TEST(FileFaults, DirectoryLockRefusesASecondWriterAndDiesWithItsHolder) {
  const fs::path dir = testing::CreateTestDir() / "run";
  {
    DirectoryLock first(dir, "m3vs train");
    EXPECT_TRUE(fs::exists(dir / ".m3vs.lock"));
    const std::string m = Message([&] { DirectoryLock second(dir, "m3vs train"); });
    EXPECT_NE(m.find(dir.string() + ": another process (pid " + std::to_string(getpid()) + ")"),
              std::string::npos)
        << m;
    EXPECT_NE(m.find("m3vs train needs it alone"), std::string::npos) << m;
  }
  { DirectoryLock again(dir, "m3vs train"); }  // released by the destructor

  int ready[2];
  ASSERT_EQ(pipe(ready), 0);
  const pid_t holder = fork();
  if (holder == 0) {
    try {
      DirectoryLock held(dir, "child");
      if (write(ready[1], "1", 1) != 1) _exit(1);
      pause();
    } catch (...) {
      _exit(1);
    }
    _exit(0);
  }
  close(ready[1]);
  char c = 0;
  ASSERT_EQ(read(ready[0], &c, 1), 1);
  close(ready[0]);
  const std::string m = Message([&] { DirectoryLock second(dir, "m3vs train"); });
  EXPECT_NE(m.find("(pid " + std::to_string(holder) + ")"), std::string::npos) << m;
  kill(holder, SIGKILL);
  waitpid(holder, nullptr, 0);
  EXPECT_NO_THROW(DirectoryLock after(dir, "m3vs train"));
}

}  // namespace
}  // namespace m3vs
