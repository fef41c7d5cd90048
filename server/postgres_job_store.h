#pragma once
// The shared job store: the `jobs` table of a PostgreSQL database that several don_server
// processes use as one queue (`don_server --job_store=postgresql://...`, docs/scale.md).
//
// Claims are one statement, `UPDATE ... WHERE sequence = (SELECT ... FOR UPDATE SKIP LOCKED)`:
// two servers claiming at once lock different rows, never the same one, and neither waits for
// the other. A claim records the owner (one server process) and a lease; lease times come from
// the database's clock (`clock_timestamp()`), so the servers' clocks need not agree. Every write
// of a running job is a compare-and-set on (state RUNNING, owner) (JobStore::UpdateClaimed), so a
// job cancelled meanwhile stays CANCELLED and a re-claimed job keeps its new owner's state.
//
// One libpq connection per store, used by one call at a time; a broken connection is reset and
// the call retried once (UNAVAILABLE after that). Thread-safe.

#include <memory>
#include <string>

#include "absl/status/statusor.h"
#include "server/job_store.h"

namespace don::server {

/// Whether `spec` names a PostgreSQL database (starts with postgresql:// or postgres://).
bool IsPostgresUri(const std::string& spec);

struct PostgresJobStoreOptions {
  /// A libpq connection URI, e.g. postgresql://don@db.lab:5432/don
  /// (https://www.postgresql.org/docs/15/libpq-connect.html#LIBPQ-CONNSTRING).
  std::string uri;
};

class PostgresJobStore {
 public:
  /// Connects and creates the jobs table if needed (several servers may start at once: the
  /// schema is created under an advisory lock). UNAVAILABLE naming the database (its password
  /// left out) if it cannot be reached.
  static absl::StatusOr<std::unique_ptr<JobStore>> Create(const PostgresJobStoreOptions& options);
};

}  // namespace don::server
