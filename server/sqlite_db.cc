#include "server/sqlite_db.h"

#include <sqlite3.h>

#include "absl/strings/str_cat.h"
#include "core/common/status_macros.h"

namespace don::server {
namespace {

absl::StatusCode CodeFor(int rc) {
  switch (rc & 0xff) {
    case SQLITE_CONSTRAINT:
      return absl::StatusCode::kAlreadyExists;
    case SQLITE_BUSY:
    case SQLITE_LOCKED:
      return absl::StatusCode::kUnavailable;
    case SQLITE_FULL:
      return absl::StatusCode::kResourceExhausted;
    case SQLITE_CORRUPT:
    case SQLITE_NOTADB:
      return absl::StatusCode::kDataLoss;
    case SQLITE_CANTOPEN:
    case SQLITE_PERM:
    case SQLITE_READONLY:
      return absl::StatusCode::kPermissionDenied;
    default:
      return absl::StatusCode::kInternal;
  }
}

}  // namespace

absl::StatusOr<std::unique_ptr<SqliteDb>> SqliteDb::Open(const std::filesystem::path& path) {
  sqlite3* db = nullptr;
  const int rc =
      sqlite3_open_v2(path.c_str(), &db,
                      SQLITE_OPEN_READWRITE | SQLITE_OPEN_CREATE | SQLITE_OPEN_FULLMUTEX, nullptr);
  if (rc != SQLITE_OK) {
    const std::string message = db ? sqlite3_errmsg(db) : sqlite3_errstr(rc);
    sqlite3_close(db);
    return absl::Status(CodeFor(rc),
                        absl::StrCat("cannot open database ", path.string(), ": ", message));
  }
  sqlite3_busy_timeout(db, 5000);
  std::unique_ptr<SqliteDb> result(new SqliteDb(db, path));
  DON_RETURN_IF_ERROR(
      result->Exec("PRAGMA journal_mode=WAL; PRAGMA synchronous=NORMAL; PRAGMA foreign_keys=ON;"));
  auto mode = result->Query("PRAGMA journal_mode;");
  if (!mode.ok()) return mode.status();
  if (mode->empty() || SqlText((*mode)[0][0]) != "wal") {
    return absl::FailedPreconditionError(
        absl::StrCat("database ", path.string(), " cannot use WAL journaling"));
  }
  return result;
}

SqliteDb::~SqliteDb() { sqlite3_close_v2(db_); }

absl::Status SqliteDb::Error(const std::string& what) const {
  return absl::Status(CodeFor(sqlite3_extended_errcode(db_)),
                      absl::StrCat(what, ": ", sqlite3_errmsg(db_), " (", path_.string(), ")"));
}

absl::Status SqliteDb::Exec(const std::string& sql) {
  std::lock_guard<std::recursive_mutex> lock(mutex_);
  char* error = nullptr;
  if (sqlite3_exec(db_, sql.c_str(), nullptr, nullptr, &error) != SQLITE_OK) {
    const std::string message = error ? error : "unknown error";
    sqlite3_free(error);
    return absl::Status(CodeFor(sqlite3_extended_errcode(db_)),
                        absl::StrCat("sqlite: ", message, " in `", sql, "`"));
  }
  return absl::OkStatus();
}

absl::StatusOr<std::vector<SqlRow>> SqliteDb::Query(const std::string& sql,
                                                    const std::vector<SqlValue>& params) {
  std::lock_guard<std::recursive_mutex> lock(mutex_);
  sqlite3_stmt* statement = nullptr;
  if (sqlite3_prepare_v2(db_, sql.c_str(), -1, &statement, nullptr) != SQLITE_OK) {
    return Error(absl::StrCat("prepare `", sql, "`"));
  }
  std::unique_ptr<sqlite3_stmt, int (*)(sqlite3_stmt*)> guard(statement, sqlite3_finalize);
  for (size_t i = 0; i < params.size(); ++i) {
    const int index = static_cast<int>(i) + 1;
    int rc = SQLITE_OK;
    if (std::holds_alternative<std::nullptr_t>(params[i])) {
      rc = sqlite3_bind_null(statement, index);
    } else if (const auto* v = std::get_if<int64_t>(&params[i])) {
      rc = sqlite3_bind_int64(statement, index, *v);
    } else if (const auto* d = std::get_if<double>(&params[i])) {
      rc = sqlite3_bind_double(statement, index, *d);
    } else {
      const std::string& text = std::get<std::string>(params[i]);
      rc = sqlite3_bind_text(statement, index, text.data(), static_cast<int>(text.size()),
                             SQLITE_TRANSIENT);
    }
    if (rc != SQLITE_OK) return Error(absl::StrCat("bind parameter ", index));
  }
  std::vector<SqlRow> rows;
  while (true) {
    const int rc = sqlite3_step(statement);
    if (rc == SQLITE_DONE) break;
    if (rc != SQLITE_ROW) return Error(absl::StrCat("step `", sql, "`"));
    const int columns = sqlite3_column_count(statement);
    SqlRow row(columns);
    for (int c = 0; c < columns; ++c) {
      switch (sqlite3_column_type(statement, c)) {
        case SQLITE_INTEGER:
          row[c] = static_cast<int64_t>(sqlite3_column_int64(statement, c));
          break;
        case SQLITE_FLOAT:
          row[c] = sqlite3_column_double(statement, c);
          break;
        case SQLITE_NULL:
          row[c] = nullptr;
          break;
        default: {
          const auto* text = reinterpret_cast<const char*>(sqlite3_column_text(statement, c));
          row[c] = std::string(text, sqlite3_column_bytes(statement, c));
        }
      }
    }
    rows.push_back(std::move(row));
  }
  return rows;
}

int64_t SqliteDb::Changes() {
  std::lock_guard<std::recursive_mutex> lock(mutex_);
  return sqlite3_changes(db_);
}

}  // namespace don::server
