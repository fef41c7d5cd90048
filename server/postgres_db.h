#pragma once
// The registry's SqlDb on PostgreSQL: servers that share a job queue
// (`--job_store=postgresql://...`) keep their scenes, models, model names and labels in the
// same database, so each one lists and serves what any of them stored (the files stay in the
// shared data root; docs/scale.md).
//
// Statements are the stores' own (?1 placeholders are sent as $1); parameters go as text and
// results come back typed by their columns (BIGINT/INTEGER/BOOLEAN as int64, DOUBLE PRECISION
// and NUMERIC as double, the rest as text). One connection, reset and retried once when it
// breaks (PgConnection). Thread-safe: every call holds mutex().

#include <memory>
#include <string>

#include "absl/status/statusor.h"
#include "server/sql_db.h"

namespace don::server {

class PgConnection;

class PostgresDb : public SqlDb {
 public:
  /// UNAVAILABLE (naming the database, its password left out) when it cannot be reached.
  static absl::StatusOr<std::unique_ptr<PostgresDb>> Open(const std::string& uri);
  ~PostgresDb() override;

  absl::StatusOr<std::vector<SqlRow>> Query(const std::string& sql,
                                            const std::vector<SqlValue>& params = {}) override;
  /// Runs one or more statements without parameters.
  absl::Status Exec(const std::string& sql) override;
  int64_t Changes() override;
  SqlDialect dialect() const override { return SqlDialect::kPostgres; }
  absl::Status Begin() override { return Exec("BEGIN"); }
  std::recursive_mutex& mutex() override { return mutex_; }

 private:
  explicit PostgresDb(std::unique_ptr<PgConnection> connection);

  std::unique_ptr<PgConnection> connection_;
  int64_t changes_ = 0;
  std::recursive_mutex mutex_;
};

/// `sql` with SQLite's ?N placeholders as PostgreSQL's $N (outside quoted literals).
std::string PostgresPlaceholders(const std::string& sql);

}  // namespace don::server
