#pragma once
// Whole-file writes that a crash cannot leave half done.

#include <filesystem>
#include <string>

#include "absl/status/status.h"

namespace don::server {

/// Writes `bytes` to `path` atomically: to `path`.tmp, fsync, rename over `path`. INTERNAL
/// naming the file on failure (the temp file is removed).
absl::Status WriteFileAtomically(const std::filesystem::path& path, const std::string& bytes);

}  // namespace don::server
