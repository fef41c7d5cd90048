#include "core/sim/zip_archive.h"

#include <zip.h>

#include <filesystem>
#include <utility>

#include "absl/status/status.h"
#include "absl/strings/str_cat.h"

namespace don::sim {

absl::StatusOr<std::unique_ptr<ZipArchive>> ZipArchive::Open(const std::string& path) {
  std::error_code error;
  if (!std::filesystem::is_regular_file(path, error)) {
    return absl::NotFoundError(absl::StrCat("zip archive '", path, "' does not exist"));
  }
  int error_code = 0;
  zip_t* archive = zip_open(path.c_str(), ZIP_RDONLY, &error_code);
  if (archive == nullptr) {
    zip_error_t zip_error;
    zip_error_init_with_code(&zip_error, error_code);
    std::string message = zip_error_strerror(&zip_error);
    zip_error_fini(&zip_error);
    return absl::DataLossError(absl::StrCat("cannot open zip archive '", path, "': ", message));
  }
  return std::unique_ptr<ZipArchive>(new ZipArchive(path, archive));
}

ZipArchive::ZipArchive(std::string path, zip_t* archive)
    : path_(std::move(path)), archive_(archive) {
  const zip_int64_t count = zip_get_num_entries(archive_, 0);
  entry_names_.reserve(static_cast<size_t>(count > 0 ? count : 0));
  for (zip_int64_t i = 0; i < count; ++i) {
    const char* name = zip_get_name(archive_, static_cast<zip_uint64_t>(i), ZIP_FL_ENC_GUESS);
    if (name != nullptr) entry_names_.emplace_back(name);
  }
}

ZipArchive::~ZipArchive() { zip_discard(archive_); }

bool ZipArchive::Contains(const std::string& entry_name) const {
  std::lock_guard<std::mutex> lock(mutex_);
  return zip_name_locate(archive_, entry_name.c_str(), 0) >= 0;
}

absl::StatusOr<std::string> ZipArchive::Read(const std::string& entry_name) const {
  std::lock_guard<std::mutex> lock(mutex_);
  const zip_int64_t index = zip_name_locate(archive_, entry_name.c_str(), 0);
  if (index < 0) {
    return absl::NotFoundError(
        absl::StrCat("no entry '", entry_name, "' in zip archive '", path_, "'"));
  }
  zip_stat_t stat;
  zip_stat_init(&stat);
  if (zip_stat_index(archive_, static_cast<zip_uint64_t>(index), 0, &stat) != 0 ||
      (stat.valid & ZIP_STAT_SIZE) == 0) {
    return absl::DataLossError(
        absl::StrCat("cannot stat entry '", entry_name, "' in zip archive '", path_, "'"));
  }
  zip_file_t* file = zip_fopen_index(archive_, static_cast<zip_uint64_t>(index), 0);
  if (file == nullptr) {
    return absl::DataLossError(absl::StrCat("cannot open entry '", entry_name, "' in zip archive '",
                                            path_, "': ", zip_strerror(archive_)));
  }
  std::string bytes(static_cast<size_t>(stat.size), '\0');
  zip_uint64_t done = 0;
  while (done < stat.size) {
    const zip_int64_t n = zip_fread(file, bytes.data() + done, stat.size - done);
    if (n <= 0) break;
    done += static_cast<zip_uint64_t>(n);
  }
  zip_fclose(file);
  if (done != stat.size) {
    return absl::DataLossError(absl::StrCat("short read of entry '", entry_name,
                                            "' in zip archive '", path_, "': ", done, " of ",
                                            stat.size, " bytes"));
  }
  return bytes;
}

}  // namespace don::sim
