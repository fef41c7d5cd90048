#include "server/scene_store.h"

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
    "id, job_id, objects, frame_count, create_time_ns, sequence, request_id";

SceneRecord FromRow(const SqlRow& row) {
  SceneRecord scene;
  scene.id = SqlText(row[0]);
  scene.job_id = SqlText(row[1]);
  const std::string objects = SqlText(row[2]);
  if (!objects.empty()) scene.objects = absl::StrSplit(objects, ',');
  scene.frame_count = static_cast<int>(SqlInt(row[3]));
  scene.create_time_ns = SqlInt(row[4]);
  scene.sequence = SqlInt(row[5]);
  scene.request_id = SqlText(row[6]);
  return scene;
}

absl::Status FileError(const std::string& what, const fs::path& path,
                       const std::error_code& error) {
  return absl::InternalError(absl::StrCat(what, " ", path.string(), ": ", error.message()));
}

// The SQLite file's schema; data directories of earlier servers gain the newer columns.
absl::Status CreateSqliteSchema(SqlDb* db) {
  DON_RETURN_IF_ERROR(db->Exec(R"sql(
    CREATE TABLE IF NOT EXISTS scenes (
      sequence INTEGER PRIMARY KEY AUTOINCREMENT,
      id TEXT NOT NULL UNIQUE,
      job_id TEXT NOT NULL DEFAULT '',
      objects TEXT NOT NULL DEFAULT '',
      frame_count INTEGER NOT NULL,
      create_time_ns INTEGER NOT NULL);
  )sql"));
  // Added with ImportScene: data directories of earlier servers gain the column.
  DON_ASSIGN_OR_RETURN(auto columns, db->Query("SELECT name FROM pragma_table_info('scenes')"));
  bool has_request_id = false;
  for (const SqlRow& column : columns) has_request_id |= SqlText(column[0]) == "request_id";
  if (!has_request_id) {
    DON_RETURN_IF_ERROR(
        db->Exec("ALTER TABLE scenes ADD COLUMN request_id TEXT NOT NULL DEFAULT ''"));
  }
  return absl::OkStatus();
}

// The shared database's (several servers may start at once: one at a time, under an advisory
// lock).
absl::Status CreatePostgresSchema(SqlDb* db) {
  return db->Exec(R"sql(
    BEGIN;
    SELECT pg_advisory_xact_lock(8033);
    CREATE TABLE IF NOT EXISTS scenes (
      sequence BIGSERIAL PRIMARY KEY,
      id TEXT NOT NULL UNIQUE,
      job_id TEXT NOT NULL DEFAULT '',
      objects TEXT NOT NULL DEFAULT '',
      frame_count BIGINT NOT NULL,
      create_time_ns BIGINT NOT NULL,
      request_id TEXT NOT NULL DEFAULT '');
    COMMIT;
  )sql");
}

}  // namespace

absl::StatusOr<std::unique_ptr<SceneStore>> SceneStore::Create(SqlDb* db,
                                                               const fs::path& scenes_dir,
                                                               bool remove_leftovers) {
  std::error_code error;
  fs::create_directories(scenes_dir, error);
  if (error) return FileError("cannot create", scenes_dir, error);
  DON_RETURN_IF_ERROR(db->dialect() == SqlDialect::kPostgres ? CreatePostgresSchema(db)
                                                              : CreateSqliteSchema(db));
  for (const auto& entry : fs::directory_iterator(scenes_dir, error)) {
    if (!remove_leftovers) break;
    const std::string name = entry.path().filename().string();
    if (name.rfind(".staging-", 0) == 0 || name.rfind(".trash-", 0) == 0) {
      fs::remove_all(entry.path(), error);
      LogEvent("scene_staging_removed", {{"path", entry.path().string()}});
    }
  }
  return std::unique_ptr<SceneStore>(new SceneStore(db, scenes_dir));
}

absl::StatusOr<fs::path> SceneStore::MakeStagingDir(const std::string& id) {
  DON_RETURN_IF_ERROR(ValidateId(id, "scene id"));
  const fs::path path = StagingPath(id);
  std::error_code error;
  fs::remove_all(path, error);
  fs::create_directories(path, error);
  if (error) return FileError("cannot create", path, error);
  return path;
}

void SceneStore::DiscardStaging(const std::string& id) {
  if (!ValidateId(id, "scene id").ok()) return;
  std::error_code error;
  fs::remove_all(StagingPath(id), error);
}

absl::Status SceneStore::Commit(const SceneRecord& record) {
  DON_ASSIGN_OR_RETURN(const fs::path target, SceneDir(record.id));
  std::lock_guard<std::recursive_mutex> lock(db_->mutex());
  if (fs::exists(target)) {
    return absl::AlreadyExistsError(absl::StrCat("scene scenes/", record.id, " already exists"));
  }
  std::error_code error;
  fs::rename(StagingPath(record.id), target, error);
  if (error) return FileError("cannot move the scene into", target, error);
  absl::Status inserted =
      db_->Query(
             "INSERT INTO scenes (id, job_id, objects, frame_count, create_time_ns, request_id) "
             "VALUES (?1, ?2, ?3, ?4, ?5, ?6)",
             {record.id, record.job_id, absl::StrJoin(record.objects, ","),
              static_cast<int64_t>(record.frame_count), record.create_time_ns,
              record.request_id})
          .status();
  if (!inserted.ok()) fs::remove_all(target, error);
  return inserted;
}

absl::StatusOr<SceneRecord> SceneStore::Get(const std::string& id) {
  DON_ASSIGN_OR_RETURN(
      auto rows, db_->Query(absl::StrCat("SELECT ", kColumns, " FROM scenes WHERE id = ?1"), {id}));
  if (rows.empty()) return absl::NotFoundError(absl::StrCat("scene scenes/", id, " not found"));
  return FromRow(rows[0]);
}

absl::StatusOr<SceneRecord> SceneStore::FindByRequestId(const std::string& request_id) {
  if (request_id.empty()) return absl::NotFoundError("no request_id given");
  DON_ASSIGN_OR_RETURN(auto rows,
                       db_->Query(absl::StrCat("SELECT ", kColumns,
                                               " FROM scenes WHERE request_id = ?1 LIMIT 1"),
                                  {request_id}));
  if (rows.empty()) {
    return absl::NotFoundError(absl::StrCat("no scene was imported with request_id ", request_id));
  }
  return FromRow(rows[0]);
}

absl::StatusOr<std::vector<SceneRecord>> SceneStore::List(int64_t before_sequence, int limit) {
  DON_ASSIGN_OR_RETURN(auto rows,
                       db_->Query(absl::StrCat("SELECT ", kColumns,
                                               " FROM scenes WHERE (?1 = 0 OR sequence < ?1) "
                                               "ORDER BY sequence DESC LIMIT ",
                                               limit),
                                  {before_sequence}));
  std::vector<SceneRecord> scenes;
  for (const SqlRow& row : rows) scenes.push_back(FromRow(row));
  return scenes;
}

absl::Status SceneStore::Delete(const std::string& id) {
  DON_ASSIGN_OR_RETURN(const fs::path dir, SceneDir(id));
  {
    std::lock_guard<std::recursive_mutex> lock(db_->mutex());
    DON_RETURN_IF_ERROR(db_->Query("DELETE FROM scenes WHERE id = ?1", {id}).status());
    if (db_->Changes() == 0) {
      return absl::NotFoundError(absl::StrCat("scene scenes/", id, " not found"));
    }
  }
  const fs::path trash = scenes_dir_ / (".trash-" + id + "-" + NewId());
  std::error_code error;
  fs::rename(dir, trash, error);
  if (!error) fs::remove_all(trash, error);
  if (error)
    LogEvent("scene_delete_error", {{"path", dir.string()}, {"error", error.message()}},
             LogLevel::kWarning);
  return absl::OkStatus();
}

absl::StatusOr<fs::path> SceneStore::SceneDir(const std::string& id) const {
  DON_RETURN_IF_ERROR(ValidateId(id, "scene id"));
  return scenes_dir_ / id;
}

}  // namespace don::server
