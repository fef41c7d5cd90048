#pragma once
// The trained models the server holds: folders <data_dir>/models/<id>/ (model.pt, config.yaml,
// training_log.csv, descriptor_stats.yaml), indexed by the `models` table of the server
// database. A model's id is the id of the training job that wrote it.
//
// A model becomes visible only when complete. Its training job writes into
// models/.training-<id> (checkpoints included), which survives restarts so that the job can
// resume; Commit renames it into place and indexes it. Delete removes the index row first,
// then the folder (renamed aside, then deleted). Get, List and ModelDir's callers therefore
// never see a model being written.
//
// Thread-safe.

#include <cstdint>
#include <filesystem>
#include <memory>
#include <string>
#include <vector>

#include "absl/status/statusor.h"
#include "server/sqlite_db.h"

namespace don::server {

struct ModelRecord {
  std::string id;
  std::string job_id;
  std::vector<std::string> scenes;  ///< scene ids (not names)
  std::string preset;
  int steps = 0;
  double final_loss = 0;
  std::string backbone;  ///< "resnet18" / "resnet34"
  int descriptor_dim = 0;
  bool normalize_descriptors = false;
  int image_width = 0, image_height = 0;  ///< training resolution, pixels
  int64_t create_time_ns = 0;
  int64_t sequence = 0;
};

class ModelStore {
 public:
  static absl::StatusOr<std::unique_ptr<ModelStore>> Create(
      SqliteDb* db, const std::filesystem::path& models_dir);

  /// Where training job `id` writes its model and checkpoints (created if missing; an existing
  /// one is kept, so that a resumed job finds its checkpoint).
  absl::StatusOr<std::filesystem::path> TrainingDir(const std::string& id);
  /// Removes the training folder (a failed or cancelled job's partial model).
  void DiscardTraining(const std::string& id);
  /// Moves the training folder of `record.id` into place and indexes it. Idempotent: after a
  /// crash between the rename and the insert, a second Commit only indexes.
  absl::Status Commit(const ModelRecord& record);

  /// NOT_FOUND naming the model.
  absl::StatusOr<ModelRecord> Get(const std::string& id);
  /// Newest first, sequence < before_sequence (0: no bound).
  absl::StatusOr<std::vector<ModelRecord>> List(int64_t before_sequence, int limit);
  absl::Status Delete(const std::string& id);

  /// The folder of a committed model (id validated; the model need not exist).
  absl::StatusOr<std::filesystem::path> ModelDir(const std::string& id) const;

 private:
  ModelStore(SqliteDb* db, std::filesystem::path models_dir)
      : db_(db), models_dir_(std::move(models_dir)) {}
  std::filesystem::path TrainingPath(const std::string& id) const {
    return models_dir_ / (".training-" + id);
  }

  SqliteDb* db_;
  std::filesystem::path models_dir_;
};

}  // namespace don::server
