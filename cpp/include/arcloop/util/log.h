#pragma once
// Line-oriented logging to stderr ("2026-12-13T23:04:31.123Z arcloopd INFO message").
// Not real-time: it formats, allocates and takes a lock. The per-frame path counts
// events and a non-real-time thread logs them.
#include <sstream>
#include <string>

namespace arcloop {

enum class LogLevel { kDebug = 0, kInfo = 1, kWarning = 2, kError = 3 };

/// Parses "debug|info|warning|error" (case-insensitive); throws InvalidArgument otherwise.
LogLevel ParseLogLevel(const std::string& name);
void SetLogLevel(LogLevel level);
void SetLogName(const std::string& name);
bool LogEnabled(LogLevel level);
void LogLine(LogLevel level, const std::string& message);

template <typename... Args>
void Log(LogLevel level, Args&&... args) {
  if (!LogEnabled(level)) return;
  std::ostringstream os;
  (os << ... << args);
  LogLine(level, os.str());
}

}  // namespace arcloop
