#include "m3vs/util/logging.h"

#include <atomic>
#include <chrono>
#include <cstdio>
#include <ctime>
#include <mutex>

namespace m3vs {
namespace {

std::atomic<int> g_level{static_cast<int>(LogLevel::kInfo)};
std::mutex g_mutex;

void Write(LogLevel level, const char* tag, const std::string& message) {
  if (static_cast<int>(level) < g_level.load()) return;
  const auto now = std::chrono::system_clock::to_time_t(std::chrono::system_clock::now());
  std::tm tm{};
  localtime_r(&now, &tm);
  char stamp[16];
  std::strftime(stamp, sizeof(stamp), "%H:%M:%S", &tm);
  std::lock_guard<std::mutex> lock(g_mutex);
  std::fprintf(stderr, "[%s %s] %s\n", stamp, tag, message.c_str());
}

}  // namespace

void SetLogLevel(LogLevel level) { g_level = static_cast<int>(level); }
LogLevel GetLogLevel() { return static_cast<LogLevel>(g_level.load()); }
void LogDebug(const std::string& m) { Write(LogLevel::kDebug, "debug", m); }
void LogInfo(const std::string& m) { Write(LogLevel::kInfo, "info", m); }
void LogWarning(const std::string& m) { Write(LogLevel::kWarning, "WARNING", m); }
void LogError(const std::string& m) { Write(LogLevel::kError, "ERROR", m); }

}  // namespace m3vs
