#pragma once
// Structured one-line logs (logfmt) on stderr:
//   ts=2024-05-01T12:00:00.123Z level=info event=job_started job=jobs/0123abcd type=collect_scenes
// Values with spaces, quotes or '=' are quoted with C escapes. Thread-safe (one write per line).

#include <string>
#include <utility>
#include <vector>

namespace don::server {

enum class LogLevel { kInfo, kWarning, kError };

void LogEvent(const std::string& event,
              const std::vector<std::pair<std::string, std::string>>& fields,
              LogLevel level = LogLevel::kInfo);

/// Silences LogEvent (tests that expect noise can turn it off). Default: enabled.
void SetLoggingEnabled(bool enabled);

}  // namespace don::server
