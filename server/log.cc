#include "server/log.h"

#include <atomic>
#include <chrono>
#include <cstdio>
#include <ctime>

#include "absl/strings/escaping.h"
#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"

namespace don::server {
namespace {

std::atomic<bool> logging_enabled{true};

std::string Quote(const std::string& value) {
  const bool plain = !value.empty() && value.find_first_of(" \t\n\"=\\") == std::string::npos;
  if (plain) return value;
  return absl::StrCat("\"", absl::CEscape(value), "\"");
}

std::string Timestamp() {
  const auto now = std::chrono::system_clock::now();
  const std::time_t seconds = std::chrono::system_clock::to_time_t(now);
  const int millis = static_cast<int>(
      std::chrono::duration_cast<std::chrono::milliseconds>(now.time_since_epoch()).count() % 1000);
  std::tm utc;
  gmtime_r(&seconds, &utc);
  char buffer[32];
  std::strftime(buffer, sizeof(buffer), "%Y-%m-%dT%H:%M:%S", &utc);
  return absl::StrFormat("%s.%03dZ", buffer, millis);
}

}  // namespace

void SetLoggingEnabled(bool enabled) { logging_enabled.store(enabled); }

void LogEvent(const std::string& event,
              const std::vector<std::pair<std::string, std::string>>& fields, LogLevel level) {
  if (!logging_enabled.load()) return;
  const char* level_name = level == LogLevel::kInfo      ? "info"
                           : level == LogLevel::kWarning ? "warning"
                                                         : "error";
  std::string line =
      absl::StrCat("ts=", Timestamp(), " level=", level_name, " event=", Quote(event));
  for (const auto& [key, value] : fields) absl::StrAppend(&line, " ", key, "=", Quote(value));
  line.push_back('\n');
  std::fwrite(line.data(), 1, line.size(), stderr);
  std::fflush(stderr);
}

}  // namespace don::server
