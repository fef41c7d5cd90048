#pragma once
// The SQL database behind the scene and model registry (SceneStore, ModelStore): the data
// root's SQLite file (SqliteDb, the default) or, when several servers share a PostgreSQL job
// queue, that PostgreSQL database (PostgresDb), so that every server sees the same scenes,
// models, names and labels.
//
// Statements use ?1, ?2, ... for their parameters and SQL both dialects understand; schemas
// differ (dialect() says which to create). Thread-safe: every call takes mutex(), which a caller
// also holds around a multi-statement transaction (Begin() ... Exec("COMMIT")).

#include <cstdint>
#include <mutex>
#include <string>
#include <variant>
#include <vector>

#include "absl/status/status.h"
#include "absl/status/statusor.h"

namespace don::server {

/// A value bound to or read from a statement.
using SqlValue = std::variant<std::nullptr_t, int64_t, double, std::string>;
using SqlRow = std::vector<SqlValue>;

enum class SqlDialect { kSqlite, kPostgres };

class SqlDb {
 public:
  virtual ~SqlDb() = default;
  /// Runs one statement with bound parameters (?1, ?2, ...) and returns its rows.
  virtual absl::StatusOr<std::vector<SqlRow>> Query(const std::string& sql,
                                                    const std::vector<SqlValue>& params = {}) = 0;
  /// Runs statements without parameters (schema).
  virtual absl::Status Exec(const std::string& sql) = 0;
  /// Number of rows the last INSERT/UPDATE/DELETE on this connection changed.
  virtual int64_t Changes() = 0;
  virtual SqlDialect dialect() const = 0;
  /// Starts a transaction that will write (hold mutex() until COMMIT or ROLLBACK).
  virtual absl::Status Begin() = 0;
  virtual std::recursive_mutex& mutex() = 0;
};

/// Accessors for a row read back (checked: a type mismatch is a schema bug).
int64_t SqlInt(const SqlValue& value);
double SqlDouble(const SqlValue& value);
std::string SqlText(const SqlValue& value);  ///< NULL reads as ""

}  // namespace don::server
