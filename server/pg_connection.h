#pragma once
// One libpq connection to PostgreSQL, one statement at a time: what the shared job store
// (postgres_job_store.cc) and the shared registry (postgres_db.cc) send their SQL through.
//
// Parameters are sent as text ($1, $2, ...; the server infers their types); rows come back as
// text, with each column's type OID. A broken connection (the server restarted) is reset and the
// statement retried once. Thread-safe: one statement at a time.

#include <cstdint>
#include <memory>
#include <mutex>
#include <optional>
#include <string>
#include <vector>

#include "absl/status/statusor.h"

struct pg_conn;

namespace don::server {

using PgParam = std::optional<std::string>;  ///< nullopt: SQL NULL
using PgRow = std::vector<std::string>;      ///< NULL reads as ""

/// The rows of a statement, its columns' type OIDs and how many rows it changed.
struct PgResult {
  std::vector<PgRow> rows;
  std::vector<unsigned> column_types;
  int64_t changed = 0;
};

/// "postgresql://user:secret@host/db" -> "postgresql://user:***@host/db", for messages.
std::string UriWithoutPassword(const std::string& uri);

class PgConnection {
 public:
  /// `what` names the database's role in messages ("job store", "registry"). UNAVAILABLE, naming
  /// the database (its password left out), when it cannot be reached.
  static absl::StatusOr<std::unique_ptr<PgConnection>> Open(const std::string& uri,
                                                            const std::string& what);
  ~PgConnection();
  PgConnection(const PgConnection&) = delete;
  PgConnection& operator=(const PgConnection&) = delete;

  /// Runs `sql` with $1.. bound to `params` (without any, `sql` may hold several statements);
  /// ALREADY_EXISTS for a unique violation (naming the
  /// constraint), UNAVAILABLE when the connection broke twice, INTERNAL otherwise.
  absl::StatusOr<PgResult> Query(const std::string& sql, const std::vector<PgParam>& params = {});

  const std::string& what() const { return what_; }

 private:
  PgConnection(pg_conn* conn, std::string uri, std::string what)
      : conn_(conn), uri_(std::move(uri)), what_(std::move(what)) {}
  absl::StatusOr<PgResult> QueryOnce(const std::string& sql, const std::vector<PgParam>& params);

  pg_conn* conn_;
  const std::string uri_;
  const std::string what_;
  std::mutex mutex_;
};

}  // namespace don::server
