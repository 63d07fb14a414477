// A small logging facade (no LOG/CHECK macros: they clash with c10's, see docs/architecture.md).
// Messages go to stderr with a level tag; SetLogLevel filters them.
#pragma once

#include <string>

namespace m3vs {

enum class LogLevel { kDebug = 0, kInfo = 1, kWarning = 2, kError = 3, kOff = 4 };

void SetLogLevel(LogLevel level);
LogLevel GetLogLevel();

void LogDebug(const std::string& message);
void LogInfo(const std::string& message);
void LogWarning(const std::string& message);
void LogError(const std::string& message);

}  // namespace m3vs
