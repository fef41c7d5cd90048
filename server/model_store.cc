#include "server/model_store.h"

#include "absl/strings/str_cat.h"
#include "absl/strings/str_join.h"
#include "absl/strings/str_split.h"
#include "core/common/status_macros.h"
#include "server/log.h"
#include "server/resource_names.h"

namespace don::server {
namespace fs = std::filesystem;
namespace {

constexpr char kColumns[] =
    "id, job_id, scenes, preset, steps, final_loss, backbone, descriptor_dim, "
    "normalize_descriptors, image_width, image_height, create_time_ns, sequence";

ModelRecord FromRow(const SqlRow& row) {
  ModelRecord model;
  model.id = SqlText(row[0]);
  model.job_id = SqlText(row[1]);
  const std::string scenes = SqlText(row[2]);
  if (!scenes.empty()) model.scenes = absl::StrSplit(scenes, ',');
  model.preset = SqlText(row[3]);
  model.steps = static_cast<int>(SqlInt(row[4]));
  model.final_loss = SqlDouble(row[5]);
  model.backbone = SqlText(row[6]);
  model.descriptor_dim = static_cast<int>(SqlInt(row[7]));
  model.normalize_descriptors = SqlInt(row[8]) != 0;
  model.image_width = static_cast<int>(SqlInt(row[9]));
  model.image_height = static_cast<int>(SqlInt(row[10]));
  model.create_time_ns = SqlInt(row[11]);
  model.sequence = SqlInt(row[12]);
  return model;
}

absl::Status FileError(const std::string& what, const fs::path& path,
                       const std::error_code& error) {
  return absl::InternalError(absl::StrCat(what, " ", path.string(), ": ", error.message()));
}

}  // namespace

absl::StatusOr<std::unique_ptr<ModelStore>> ModelStore::Create(SqliteDb* db,
                                                               const fs::path& models_dir) {
  std::error_code error;
  fs::create_directories(models_dir, error);
  if (error) return FileError("cannot create", models_dir, error);
  DON_RETURN_IF_ERROR(db->Exec(R"sql(
    CREATE TABLE IF NOT EXISTS models (
      sequence INTEGER PRIMARY KEY AUTOINCREMENT,
      id TEXT NOT NULL UNIQUE,
      job_id TEXT NOT NULL DEFAULT '',
      scenes TEXT NOT NULL DEFAULT '',
      preset TEXT NOT NULL DEFAULT '',
      steps INTEGER NOT NULL,
      final_loss REAL NOT NULL,
      backbone TEXT NOT NULL,
      descriptor_dim INTEGER NOT NULL,
      normalize_descriptors INTEGER NOT NULL,
      image_width INTEGER NOT NULL,
      image_height INTEGER NOT NULL,
      create_time_ns INTEGER NOT NULL);
  )sql"));
  // Training folders stay (their jobs resume); only deletions cut short are finished here.
  for (const auto& entry : fs::directory_iterator(models_dir, error)) {
    if (entry.path().filename().string().rfind(".trash-", 0) == 0) {
      fs::remove_all(entry.path(), error);
      LogEvent("model_trash_removed", {{"path", entry.path().string()}});
    }
  }
  return std::unique_ptr<ModelStore>(new ModelStore(db, models_dir));
}

absl::StatusOr<fs::path> ModelStore::TrainingDir(const std::string& id) {
  DON_RETURN_IF_ERROR(ValidateId(id, "model id"));
  const fs::path path = TrainingPath(id);
  std::error_code error;
  fs::create_directories(path, error);
  if (error) return FileError("cannot create", path, error);
  return path;
}

void ModelStore::DiscardTraining(const std::string& id) {
  if (!ValidateId(id, "model id").ok()) return;
  std::error_code error;
  fs::remove_all(TrainingPath(id), error);
}

absl::Status ModelStore::Commit(const ModelRecord& record) {
  DON_ASSIGN_OR_RETURN(const fs::path target, ModelDir(record.id));
  std::lock_guard<std::recursive_mutex> lock(db_->mutex());
  DON_ASSIGN_OR_RETURN(auto existing,
                       db_->Query("SELECT id FROM models WHERE id = ?1", {record.id}));
  if (!existing.empty()) return absl::OkStatus();
  std::error_code error;
  const fs::path training = TrainingPath(record.id);
  if (fs::exists(training)) {
    if (fs::exists(target)) fs::remove_all(target, error);  // a partial earlier rename target
    fs::rename(training, target, error);
    if (error) return FileError("cannot move the model into", target, error);
  } else if (!fs::exists(target / "model.pt")) {
    return absl::InternalError(
        absl::StrCat("model models/", record.id, " has neither a training folder nor model.pt"));
  }
  return db_
      ->Query(
          "INSERT INTO models (id, job_id, scenes, preset, steps, final_loss, backbone, "
          "descriptor_dim, normalize_descriptors, image_width, image_height, create_time_ns) "
          "VALUES (?1, ?2, ?3, ?4, ?5, ?6, ?7, ?8, ?9, ?10, ?11, ?12)",
          {record.id, record.job_id, absl::StrJoin(record.scenes, ","), record.preset,
           static_cast<int64_t>(record.steps), record.final_loss, record.backbone,
           static_cast<int64_t>(record.descriptor_dim),
           static_cast<int64_t>(record.normalize_descriptors ? 1 : 0),
           static_cast<int64_t>(record.image_width), static_cast<int64_t>(record.image_height),
           record.create_time_ns})
      .status();
}

absl::StatusOr<ModelRecord> ModelStore::Get(const std::string& id) {
  DON_ASSIGN_OR_RETURN(
      auto rows, db_->Query(absl::StrCat("SELECT ", kColumns, " FROM models WHERE id = ?1"), {id}));
  if (rows.empty()) return absl::NotFoundError(absl::StrCat("model models/", id, " not found"));
  return FromRow(rows[0]);
}

absl::StatusOr<std::vector<ModelRecord>> ModelStore::List(int64_t before_sequence, int limit) {
  DON_ASSIGN_OR_RETURN(auto rows,
                       db_->Query(absl::StrCat("SELECT ", kColumns,
                                               " FROM models WHERE (?1 = 0 OR sequence < ?1) "
                                               "ORDER BY sequence DESC LIMIT ",
                                               limit),
                                  {before_sequence}));
  std::vector<ModelRecord> models;
  for (const SqlRow& row : rows) models.push_back(FromRow(row));
  return models;
}

absl::Status ModelStore::Delete(const std::string& id) {
  DON_ASSIGN_OR_RETURN(const fs::path dir, ModelDir(id));
  {
    std::lock_guard<std::recursive_mutex> lock(db_->mutex());
    DON_RETURN_IF_ERROR(db_->Query("DELETE FROM models WHERE id = ?1", {id}).status());
    if (db_->Changes() == 0) {
      return absl::NotFoundError(absl::StrCat("model models/", id, " not found"));
    }
  }
  const fs::path trash = models_dir_ / (".trash-" + id + "-" + NewId());
  std::error_code error;
  fs::rename(dir, trash, error);
  if (!error) fs::remove_all(trash, error);
  if (error) {
    LogEvent("model_delete_error", {{"path", dir.string()}, {"error", error.message()}},
             LogLevel::kWarning);
  }
  return absl::OkStatus();
}

absl::StatusOr<fs::path> ModelStore::ModelDir(const std::string& id) const {
  DON_RETURN_IF_ERROR(ValidateId(id, "model id"));
  return models_dir_ / id;
}

}  // namespace don::server
