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
// Names, versions and labels (server/model_names.h): a model committed with a `model_name`
// becomes the next version of that name (1, 2, ...; numbers are never reused, even after a
// version is deleted), assigned in the same transaction as its index row. Labels map
// (name, label) to a version in the `model_labels` table; moving one is one UPDATE, so a reader
// sees the old version or the new one, never neither.
//
// Thread-safe.

#include <cstdint>
#include <filesystem>
#include <memory>
#include <optional>
#include <string>
#include <vector>

#include "absl/status/statusor.h"
#include "server/sql_db.h"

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
  std::string model_name;           ///< "" for an unnamed model
  int64_t version = 0;              ///< 1, 2, ... within model_name; 0 when unnamed
  std::vector<std::string> labels;  ///< labels pointing at this version, sorted (read back only)
};

class ModelStore {
 public:
  static absl::StatusOr<std::unique_ptr<ModelStore>> Create(
      SqlDb* db, const std::filesystem::path& models_dir);

  /// Where training job `id` writes its model and checkpoints (created if missing; an existing
  /// one is kept, so that a resumed job finds its checkpoint).
  absl::StatusOr<std::filesystem::path> TrainingDir(const std::string& id);
  /// Removes the training folder (a failed or cancelled job's partial model).
  void DiscardTraining(const std::string& id);
  /// Moves the training folder of `record.id` into place and indexes it; a record with a
  /// model_name gets that name's next version (record.version is ignored). Idempotent: after a
  /// crash between the rename and the insert, a second Commit only indexes.
  absl::Status Commit(const ModelRecord& record);

  /// NOT_FOUND naming the model.
  absl::StatusOr<ModelRecord> Get(const std::string& id);
  /// Newest first, sequence < before_sequence (0: no bound).
  absl::StatusOr<std::vector<ModelRecord>> List(int64_t before_sequence, int limit);
  /// FAILED_PRECONDITION, naming the labels, while a label points at the model's version.
  absl::Status Delete(const std::string& id);

  /// Whether any version of `model_name` was ever committed.
  absl::StatusOr<bool> HasModelName(const std::string& model_name);
  /// The versions of `model_name`, newest first.
  absl::StatusOr<std::vector<ModelRecord>> ListVersions(const std::string& model_name);
  /// NOT_FOUND naming the name and version.
  absl::StatusOr<ModelRecord> GetVersion(const std::string& model_name, int64_t version);
  /// The version `label` of `model_name` points at; NOT_FOUND naming both.
  absl::StatusOr<int64_t> LabelVersion(const std::string& model_name, const std::string& label);
  /// The version `label` points at, read in one statement with the label (so a concurrent move
  /// gives the old version or the new one). NOT_FOUND naming the name and label.
  absl::StatusOr<ModelRecord> GetLabelled(const std::string& model_name, const std::string& label);
  /// Points `label` at `version` (creating or moving it), in one statement. NOT_FOUND when
  /// the version does not exist. With `expected_version`, a compare-and-set under the database
  /// lock: ABORTED, naming the version the label points at now (or that it does not exist),
  /// unless it points at *expected_version (0: the label must not exist yet).
  absl::Status SetLabel(const std::string& model_name, const std::string& label,
                        int64_t version, std::optional<int64_t> expected_version = std::nullopt);
  /// NOT_FOUND when the label does not exist.
  absl::Status RemoveLabel(const std::string& model_name, const std::string& label);

  /// The folder of a committed model (id validated; the model need not exist).
  absl::StatusOr<std::filesystem::path> ModelDir(const std::string& id) const;

 private:
  ModelStore(SqlDb* db, std::filesystem::path models_dir)
      : db_(db), models_dir_(std::move(models_dir)) {}
  std::filesystem::path TrainingPath(const std::string& id) const {
    return models_dir_ / (".training-" + id);
  }

  absl::Status Insert(const ModelRecord& record);  // with the db's mutex held
  absl::Status AddLabels(ModelRecord* record);

  SqlDb* db_;
  std::filesystem::path models_dir_;
};

}  // namespace don::server
