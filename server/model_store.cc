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
    "normalize_descriptors, image_width, image_height, create_time_ns, sequence, model_name, "
    "version";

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
  model.model_name = SqlText(row[13]);
  model.version = SqlInt(row[14]);
  return model;
}

absl::Status FileError(const std::string& what, const fs::path& path,
                       const std::error_code& error) {
  return absl::InternalError(absl::StrCat(what, " ", path.string(), ": ", error.message()));
}

// The SQLite file's schema; data directories of earlier servers gain the newer columns.
absl::Status CreateSqliteSchema(SqlDb* db) {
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
  // Added with model names: data directories of earlier servers gain the columns.
  DON_ASSIGN_OR_RETURN(auto columns, db->Query("SELECT name FROM pragma_table_info('models')"));
  bool has_model_name = false;
  for (const SqlRow& column : columns) has_model_name |= SqlText(column[0]) == "model_name";
  if (!has_model_name) {
    DON_RETURN_IF_ERROR(db->Exec(
        "ALTER TABLE models ADD COLUMN model_name TEXT NOT NULL DEFAULT '';"
        "ALTER TABLE models ADD COLUMN version INTEGER NOT NULL DEFAULT 0;"));
  }
  DON_RETURN_IF_ERROR(db->Exec(R"sql(
    CREATE UNIQUE INDEX IF NOT EXISTS models_by_version ON models (model_name, version)
      WHERE model_name != '';
    CREATE TABLE IF NOT EXISTS model_names (
      name TEXT PRIMARY KEY,
      last_version INTEGER NOT NULL);
    CREATE TABLE IF NOT EXISTS model_labels (
      model_name TEXT NOT NULL,
      label TEXT NOT NULL,
      version INTEGER NOT NULL,
      PRIMARY KEY (model_name, label));
  )sql"));
  return absl::OkStatus();
}

// The shared database's (several servers may start at once: one at a time, under an advisory
// lock).
absl::Status CreatePostgresSchema(SqlDb* db) {
  return db->Exec(R"sql(
    BEGIN;
    SELECT pg_advisory_xact_lock(8032);
    CREATE TABLE IF NOT EXISTS models (
      sequence BIGSERIAL PRIMARY KEY,
      id TEXT NOT NULL UNIQUE,
      job_id TEXT NOT NULL DEFAULT '',
      scenes TEXT NOT NULL DEFAULT '',
      preset TEXT NOT NULL DEFAULT '',
      steps BIGINT NOT NULL,
      final_loss DOUBLE PRECISION NOT NULL,
      backbone TEXT NOT NULL,
      descriptor_dim BIGINT NOT NULL,
      normalize_descriptors BIGINT NOT NULL,
      image_width BIGINT NOT NULL,
      image_height BIGINT NOT NULL,
      create_time_ns BIGINT NOT NULL,
      model_name TEXT NOT NULL DEFAULT '',
      version BIGINT NOT NULL DEFAULT 0);
    CREATE UNIQUE INDEX IF NOT EXISTS models_by_version ON models (model_name, version)
      WHERE model_name != '';
    CREATE TABLE IF NOT EXISTS model_names (
      name TEXT PRIMARY KEY,
      last_version BIGINT NOT NULL);
    CREATE TABLE IF NOT EXISTS model_labels (
      model_name TEXT NOT NULL,
      label TEXT NOT NULL,
      version BIGINT NOT NULL,
      PRIMARY KEY (model_name, label));
    COMMIT;
  )sql");
}

}  // namespace

absl::StatusOr<std::unique_ptr<ModelStore>> ModelStore::Create(SqlDb* db,
                                                               const fs::path& models_dir) {
  std::error_code error;
  fs::create_directories(models_dir, error);
  if (error) return FileError("cannot create", models_dir, error);
  DON_RETURN_IF_ERROR(db->dialect() == SqlDialect::kPostgres ? CreatePostgresSchema(db)
                                                              : CreateSqliteSchema(db));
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
  return Insert(record);
}

absl::Status ModelStore::Insert(const ModelRecord& record) {
  std::lock_guard<std::recursive_mutex> lock(db_->mutex());
  DON_RETURN_IF_ERROR(db_->Begin());
  absl::Status status = [&]() -> absl::Status {
    int64_t version = 0;
    if (!record.model_name.empty()) {
      DON_RETURN_IF_ERROR(
          db_->Query("INSERT INTO model_names (name, last_version) VALUES (?1, 1) "
                     "ON CONFLICT (name) DO UPDATE "
                     "SET last_version = model_names.last_version + 1",
                     {record.model_name})
              .status());
      DON_ASSIGN_OR_RETURN(auto rows, db_->Query("SELECT last_version FROM model_names WHERE "
                                                 "name = ?1",
                                                 {record.model_name}));
      if (rows.empty()) return absl::InternalError("model_names lost a row inside a transaction");
      version = SqlInt(rows[0][0]);
    }
    return db_
        ->Query(
            "INSERT INTO models (id, job_id, scenes, preset, steps, final_loss, backbone, "
            "descriptor_dim, normalize_descriptors, image_width, image_height, create_time_ns, "
            "model_name, version) "
            "VALUES (?1, ?2, ?3, ?4, ?5, ?6, ?7, ?8, ?9, ?10, ?11, ?12, ?13, ?14)",
            {record.id, record.job_id, absl::StrJoin(record.scenes, ","), record.preset,
             static_cast<int64_t>(record.steps), record.final_loss, record.backbone,
             static_cast<int64_t>(record.descriptor_dim),
             static_cast<int64_t>(record.normalize_descriptors ? 1 : 0),
             static_cast<int64_t>(record.image_width), static_cast<int64_t>(record.image_height),
             record.create_time_ns, record.model_name, version})
        .status();
  }();
  if (!status.ok()) {
    (void)db_->Exec("ROLLBACK");
    return status;
  }
  return db_->Exec("COMMIT");
}

absl::Status ModelStore::AddLabels(ModelRecord* record) {
  record->labels.clear();
  if (record->model_name.empty()) return absl::OkStatus();
  DON_ASSIGN_OR_RETURN(auto rows, db_->Query("SELECT label FROM model_labels WHERE model_name = "
                                             "?1 AND version = ?2 ORDER BY label",
                                             {record->model_name, record->version}));
  for (const SqlRow& row : rows) record->labels.push_back(SqlText(row[0]));
  return absl::OkStatus();
}

absl::StatusOr<ModelRecord> ModelStore::Get(const std::string& id) {
  DON_ASSIGN_OR_RETURN(
      auto rows, db_->Query(absl::StrCat("SELECT ", kColumns, " FROM models WHERE id = ?1"), {id}));
  if (rows.empty()) return absl::NotFoundError(absl::StrCat("model models/", id, " not found"));
  ModelRecord record = FromRow(rows[0]);
  DON_RETURN_IF_ERROR(AddLabels(&record));
  return record;
}

absl::StatusOr<std::vector<ModelRecord>> ModelStore::List(int64_t before_sequence, int limit) {
  DON_ASSIGN_OR_RETURN(auto rows,
                       db_->Query(absl::StrCat("SELECT ", kColumns,
                                               " FROM models WHERE (?1 = 0 OR sequence < ?1) "
                                               "ORDER BY sequence DESC LIMIT ",
                                               limit),
                                  {before_sequence}));
  std::vector<ModelRecord> models;
  for (const SqlRow& row : rows) {
    models.push_back(FromRow(row));
    DON_RETURN_IF_ERROR(AddLabels(&models.back()));
  }
  return models;
}

absl::StatusOr<bool> ModelStore::HasModelName(const std::string& model_name) {
  DON_ASSIGN_OR_RETURN(auto rows,
                       db_->Query("SELECT 1 FROM model_names WHERE name = ?1", {model_name}));
  return !rows.empty();
}

absl::StatusOr<std::vector<ModelRecord>> ModelStore::ListVersions(const std::string& model_name) {
  DON_ASSIGN_OR_RETURN(auto rows, db_->Query(absl::StrCat("SELECT ", kColumns,
                                                          " FROM models WHERE model_name = ?1 "
                                                          "ORDER BY version DESC"),
                                             {model_name}));
  std::vector<ModelRecord> models;
  for (const SqlRow& row : rows) {
    models.push_back(FromRow(row));
    DON_RETURN_IF_ERROR(AddLabels(&models.back()));
  }
  return models;
}

absl::StatusOr<ModelRecord> ModelStore::GetVersion(const std::string& model_name,
                                                   int64_t version) {
  DON_ASSIGN_OR_RETURN(auto rows, db_->Query(absl::StrCat("SELECT ", kColumns,
                                                          " FROM models WHERE model_name = ?1 "
                                                          "AND version = ?2"),
                                             {model_name, version}));
  if (rows.empty()) {
    return absl::NotFoundError(
        absl::StrCat("model ", model_name, " has no version ", version));
  }
  ModelRecord record = FromRow(rows[0]);
  DON_RETURN_IF_ERROR(AddLabels(&record));
  return record;
}

absl::StatusOr<int64_t> ModelStore::LabelVersion(const std::string& model_name,
                                                 const std::string& label) {
  DON_ASSIGN_OR_RETURN(auto rows, db_->Query("SELECT version FROM model_labels WHERE "
                                             "model_name = ?1 AND label = ?2",
                                             {model_name, label}));
  if (rows.empty()) {
    return absl::NotFoundError(absl::StrCat("model ", model_name, " has no label ", label));
  }
  return SqlInt(rows[0][0]);
}

absl::StatusOr<ModelRecord> ModelStore::GetLabelled(const std::string& model_name,
                                                    const std::string& label) {
  std::string columns;
  for (absl::string_view column : absl::StrSplit(kColumns, ", ")) {
    absl::StrAppend(&columns, columns.empty() ? "" : ", ", "models.", column);
  }
  DON_ASSIGN_OR_RETURN(
      auto rows,
      db_->Query(absl::StrCat("SELECT ", columns,
                              " FROM model_labels JOIN models ON models.model_name = "
                              "model_labels.model_name AND models.version = model_labels.version "
                              "WHERE model_labels.model_name = ?1 AND model_labels.label = ?2"),
                 {model_name, label}));
  if (rows.empty()) {
    return absl::NotFoundError(absl::StrCat("model ", model_name, " has no label ", label));
  }
  ModelRecord record = FromRow(rows[0]);
  DON_RETURN_IF_ERROR(AddLabels(&record));
  return record;
}

absl::Status ModelStore::SetLabel(const std::string& model_name, const std::string& label,
                                  int64_t version, std::optional<int64_t> expected_version) {
  std::lock_guard<std::recursive_mutex> lock(db_->mutex());
  DON_RETURN_IF_ERROR(GetVersion(model_name, version).status());
  if (expected_version.has_value()) {
    absl::StatusOr<int64_t> current = LabelVersion(model_name, label);
    if (!current.ok() && !absl::IsNotFound(current.status())) return current.status();
    const int64_t now = current.ok() ? *current : 0;
    if (now != *expected_version) {
      return absl::AbortedError(absl::StrCat(
          "label ", label, " of ", model_name,
          current.ok() ? absl::StrCat(" points at version ", now) : std::string(" does not exist"),
          ", not ", *expected_version == 0 ? std::string("absent")
                                           : absl::StrCat("version ", *expected_version),
          " as expected; nothing changed"));
    }
  }
  return db_
      ->Query("INSERT INTO model_labels (model_name, label, version) VALUES (?1, ?2, ?3) "
              "ON CONFLICT (model_name, label) DO UPDATE SET version = excluded.version",
              {model_name, label, version})
      .status();
}

absl::Status ModelStore::RemoveLabel(const std::string& model_name, const std::string& label) {
  std::lock_guard<std::recursive_mutex> lock(db_->mutex());
  DON_RETURN_IF_ERROR(
      db_->Query("DELETE FROM model_labels WHERE model_name = ?1 AND label = ?2",
                 {model_name, label})
          .status());
  if (db_->Changes() == 0) {
    return absl::NotFoundError(absl::StrCat("model ", model_name, " has no label ", label));
  }
  return absl::OkStatus();
}

absl::Status ModelStore::Delete(const std::string& id) {
  DON_ASSIGN_OR_RETURN(const fs::path dir, ModelDir(id));
  {
    std::lock_guard<std::recursive_mutex> lock(db_->mutex());
    if (absl::StatusOr<ModelRecord> record = Get(id); record.ok() && !record->labels.empty()) {
      return absl::FailedPreconditionError(absl::StrCat(
          "models/", id, " is version ", record->version, " of ", record->model_name,
          " and labels ", absl::StrJoin(record->labels, ", "),
          " point at it; move or remove them first (SetModelLabel, DeleteModelLabel)"));
    }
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
