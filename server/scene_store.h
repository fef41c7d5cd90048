#pragma once
// The scenes the server holds: folders <data_dir>/scenes/<id>/ in the DON layout (SceneLog),
// indexed by the `scenes` table of the server database.
//
// A scene becomes visible only when complete: it is written into a staging folder
// (scenes/.staging-<id>, a name no id can take) and renamed into place by Commit. Leftover
// staging folders from a crashed process are removed on Create. Delete removes the index row
// first, then the folder (renamed aside, then deleted), so a reader never sees half a scene.
//
// Thread-safe.

#include <cstdint>
#include <filesystem>
#include <memory>
#include <string>
#include <vector>

#include "absl/status/statusor.h"
#include "server/sql_db.h"

namespace don::server {

struct SceneRecord {
  std::string id;
  std::string job_id;                ///< the job that collected it ("" if imported)
  std::string request_id;            ///< ImportScene's request_id ("" otherwise)
  std::vector<std::string> objects;  ///< object library names (simulator)
  int frame_count = 0;
  int64_t create_time_ns = 0;
  int64_t sequence = 0;
};

class SceneStore {
 public:
  /// `remove_leftovers`: remove staging and trash folders a crashed process left (false when
  /// other servers share the folder: they may be theirs, in progress).
  static absl::StatusOr<std::unique_ptr<SceneStore>> Create(
      SqlDb* db, const std::filesystem::path& scenes_dir, bool remove_leftovers = true);

  /// Where a new scene `id` is written before Commit (created empty; id validated).
  absl::StatusOr<std::filesystem::path> MakeStagingDir(const std::string& id);
  /// Discards a staging folder (e.g. after a failed or cancelled scan).
  void DiscardStaging(const std::string& id);
  /// Moves the staging folder of `record.id` into place and indexes it.
  absl::Status Commit(const SceneRecord& record);

  /// NOT_FOUND naming the scene.
  absl::StatusOr<SceneRecord> Get(const std::string& id);
  /// The scene an import with this (non-empty) request_id created; NOT_FOUND if none.
  absl::StatusOr<SceneRecord> FindByRequestId(const std::string& request_id);
  /// Newest first, sequence < before_sequence (0: no bound).
  absl::StatusOr<std::vector<SceneRecord>> List(int64_t before_sequence, int limit);
  absl::Status Delete(const std::string& id);

  /// The folder of a committed scene (id validated; the scene need not exist).
  absl::StatusOr<std::filesystem::path> SceneDir(const std::string& id) const;

 private:
  SceneStore(SqlDb* db, std::filesystem::path scenes_dir)
      : db_(db), scenes_dir_(std::move(scenes_dir)) {}
  std::filesystem::path StagingPath(const std::string& id) const {
    return scenes_dir_ / (".staging-" + id);
  }

  SqlDb* db_;
  std::filesystem::path scenes_dir_;
};

}  // namespace don::server
