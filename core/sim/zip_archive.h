#pragma once
// Read-only access to the entries of a zip archive (libzip behind a plain interface).

#include <memory>
#include <mutex>
#include <string>
#include <vector>

#include "absl/status/statusor.h"

struct zip;  // libzip's archive handle (zip_t)

namespace don::sim {

/// A zip archive opened for reading, e.g. a Sweet Home 3D furniture catalog (`.sh3f`).
///
/// Entry names are the archive's own ('/'-separated, no leading '/'), compared exactly.
/// Thread-safe: reads are serialised by an internal mutex (libzip handles are not re-entrant).
class ZipArchive {
 public:
  /// Opens `path`; NOT_FOUND if it does not exist, DATA_LOSS if it is not a readable zip.
  static absl::StatusOr<std::unique_ptr<ZipArchive>> Open(const std::string& path);

  ZipArchive(const ZipArchive&) = delete;
  ZipArchive& operator=(const ZipArchive&) = delete;
  ~ZipArchive();

  const std::string& path() const { return path_; }

  /// All entry names, in archive order (directories end with '/').
  const std::vector<std::string>& EntryNames() const { return entry_names_; }

  bool Contains(const std::string& entry_name) const;

  /// The uncompressed bytes of one entry; NOT_FOUND naming the entry and archive if absent.
  absl::StatusOr<std::string> Read(const std::string& entry_name) const;

 private:
  ZipArchive(std::string path, struct zip* archive);

  std::string path_;
  struct zip* archive_;
  std::vector<std::string> entry_names_;
  mutable std::mutex mutex_;
};

}  // namespace don::sim
