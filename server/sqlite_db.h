#pragma once
// A small RAII wrapper over one SQLite connection: WAL journal, foreign keys on, a busy timeout,
// and prepared statements with positional binding.
//
// Durability: WAL with synchronous=NORMAL survives a crash of the server process (a committed
// transaction is in the WAL before the call returns); after power loss the last transactions may
// be lost, never corrupted.
//
// Thread-safe: every call takes the connection's mutex (Lock() exposes it for multi-statement
// transactions).

#include <cstdint>
#include <filesystem>
#include <memory>
#include <mutex>
#include <string>
#include <vector>

#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "server/sql_db.h"

struct sqlite3;

namespace don::server {

class SqliteDb : public SqlDb {
 public:
  static absl::StatusOr<std::unique_ptr<SqliteDb>> Open(const std::filesystem::path& path);
  ~SqliteDb();
  SqliteDb(const SqliteDb&) = delete;
  SqliteDb& operator=(const SqliteDb&) = delete;

  /// Runs one statement with bound parameters (?1, ?2, ...) and returns its rows.
  absl::StatusOr<std::vector<SqlRow>> Query(const std::string& sql,
                                            const std::vector<SqlValue>& params = {}) override;
  /// Runs statements without parameters (schema, pragmas).
  absl::Status Exec(const std::string& sql) override;
  /// Number of rows the last INSERT/UPDATE/DELETE on this connection changed.
  int64_t Changes() override;
  SqlDialect dialect() const override { return SqlDialect::kSqlite; }
  /// BEGIN IMMEDIATE: the write lock is taken now, not at the first write.
  absl::Status Begin() override { return Exec("BEGIN IMMEDIATE"); }

  std::recursive_mutex& mutex() override { return mutex_; }

  const std::filesystem::path& path() const { return path_; }

 private:
  SqliteDb(sqlite3* db, std::filesystem::path path) : db_(db), path_(std::move(path)) {}
  absl::Status Error(const std::string& what) const;

  sqlite3* db_;
  std::filesystem::path path_;
  std::recursive_mutex mutex_;
};

}  // namespace don::server
