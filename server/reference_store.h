#pragma once
// The grasp references the server holds (GraspingService.SetReference): one small file per
// reference, <data_dir>/references/<id>.pb (a serialised don.v1.Reference: model, picked pixel,
// descriptor), so that references survive restarts. All of them are loaded into memory on
// Create (a reference is a few hundred bytes).
//
// Writes are atomic: the file is written as <id>.pb.tmp, flushed and renamed into place, so a
// crash leaves either the whole reference or none; leftover .tmp files are removed on Create,
// and an unreadable .pb file is skipped with a warning (never served half-read).
//
// Order: a reference's list sequence is its create_time in nanoseconds (made strictly
// increasing within the process), so lists are newest first across restarts.
//
// Thread-safe.

#include <cstdint>
#include <filesystem>
#include <map>
#include <memory>
#include <mutex>
#include <optional>
#include <string>
#include <vector>

#include "absl/status/statusor.h"
#include "proto/don/v1/grasping.pb.h"

namespace don::server {

class ReferenceStore {
 public:
  /// Creates `dir` if needed and loads the references in it.
  static absl::StatusOr<std::unique_ptr<ReferenceStore>> Create(const std::filesystem::path& dir);

  /// Stores `reference` under a new id: sets its name ("references/{id}") and create_time and
  /// returns it. If its request_id (non-empty) was used before, returns the earlier reference
  /// instead when `SameRequest(earlier, reference)`, ALREADY_EXISTS naming request_id otherwise.
  absl::StatusOr<v1::Reference> Add(v1::Reference reference);
  /// The reference an earlier Add with this request_id stored, if any.
  std::optional<v1::Reference> FindByRequestId(const std::string& request_id) const;
  /// NOT_FOUND naming the reference.
  absl::StatusOr<v1::Reference> Get(const std::string& id) const;
  /// Newest first, sequence < before_sequence (0: no bound); only those of `model` ("models/x")
  /// when it is not empty. Each with its sequence (for page tokens).
  std::vector<std::pair<int64_t, v1::Reference>> List(int64_t before_sequence, int limit,
                                                      const std::string& model) const;
  /// Removes the file and the entry. NOT_FOUND naming the reference.
  absl::Status Delete(const std::string& id);

  /// Whether two SetReference requests are the same request (a retry): same model, frame,
  /// pixel, image size and display name.
  static bool SameRequest(const v1::Reference& a, const v1::Reference& b);

 private:
  explicit ReferenceStore(std::filesystem::path dir) : dir_(std::move(dir)) {}
  std::filesystem::path PathOf(const std::string& id) const { return dir_ / (id + ".pb"); }

  std::filesystem::path dir_;
  mutable std::mutex mutex_;
  std::map<std::string, v1::Reference> by_id_;
  std::map<int64_t, std::string> by_sequence_;
  std::map<std::string, std::string> by_request_id_;
  int64_t last_sequence_ = 0;
};

}  // namespace don::server
