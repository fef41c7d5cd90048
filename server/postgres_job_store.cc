#include "server/postgres_job_store.h"

#include <cstdlib>
#include <mutex>
#include <optional>
#include <vector>

#include "absl/strings/numbers.h"
#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"
#include "absl/strings/str_join.h"
#include "core/common/status_macros.h"
#include "server/job_queue.h"  // NowNs
#include "server/pg_connection.h"

namespace don::server {
namespace {

// Column order of every SELECT / RETURNING below (FromRow reads it).
constexpr char kColumns[] =
    "id, type, state, COALESCE(request_id, ''), params, progress, progress_message, error_code, "
    "error_message, result, create_time_ns, start_time_ns, end_time_ns, sequence, route, owner, "
    "lease_expiry_ns, claims";

// Now on the database's clock, Unix ns (leases compare against it only).
constexpr char kNowNs[] = "(EXTRACT(EPOCH FROM clock_timestamp()) * 1000000000)::BIGINT";

constexpr char kSchema[] = R"sql(
  CREATE TABLE IF NOT EXISTS jobs (
    sequence BIGSERIAL PRIMARY KEY,
    id TEXT NOT NULL UNIQUE,
    type TEXT NOT NULL,
    state TEXT NOT NULL CHECK (state IN ('QUEUED', 'RUNNING', 'SUCCEEDED', 'FAILED',
                                         'CANCELLED', 'INTERRUPTED')),
    request_id TEXT UNIQUE,  -- NULL when the client gave none
    params TEXT NOT NULL,
    progress DOUBLE PRECISION NOT NULL DEFAULT 0,
    progress_message TEXT NOT NULL DEFAULT '',
    error_code INTEGER NOT NULL DEFAULT 0,
    error_message TEXT NOT NULL DEFAULT '',
    result TEXT NOT NULL DEFAULT '',
    create_time_ns BIGINT NOT NULL,
    start_time_ns BIGINT NOT NULL DEFAULT 0,
    end_time_ns BIGINT NOT NULL DEFAULT 0,
    route TEXT NOT NULL DEFAULT '',      -- '' any server; else the route a server claims
    owner TEXT NOT NULL DEFAULT '',      -- the server process that claimed it last
    lease_expiry_ns BIGINT NOT NULL DEFAULT 0,
    claims INTEGER NOT NULL DEFAULT 0)
)sql";
constexpr char kIndex[] = "CREATE INDEX IF NOT EXISTS jobs_by_state ON jobs (state, sequence)";

using Param = PgParam;
using Row = PgRow;

std::string Double(double value) { return absl::StrFormat("%.17g", value); }

// A text[] literal: {"a","b"} with " and \ escaped.
std::string ArrayLiteral(const std::set<std::string>& values) {
  std::vector<std::string> quoted;
  for (const std::string& value : values) {
    std::string escaped;
    for (const char c : value) {
      if (c == '"' || c == '\\') escaped.push_back('\\');
      escaped.push_back(c);
    }
    quoted.push_back(absl::StrCat("\"", escaped, "\""));
  }
  return absl::StrCat("{", absl::StrJoin(quoted, ","), "}");
}

int64_t ToInt(const std::string& text) {
  int64_t value = 0;
  if (!absl::SimpleAtoi(text, &value)) return 0;
  return value;
}

absl::StatusOr<JobRecord> FromRow(const Row& row) {
  JobRecord job;
  job.id = row[0];
  job.type = row[1];
  DON_ASSIGN_OR_RETURN(job.state, ParseJobState(row[2]));
  job.request_id = row[3];
  job.params = row[4];
  job.progress = std::strtod(row[5].c_str(), nullptr);
  job.progress_message = row[6];
  job.error_code = static_cast<int>(ToInt(row[7]));
  job.error_message = row[8];
  job.result = row[9];
  job.create_time_ns = ToInt(row[10]);
  job.start_time_ns = ToInt(row[11]);
  job.end_time_ns = ToInt(row[12]);
  job.sequence = ToInt(row[13]);
  job.route = row[14];
  job.owner = row[15];
  job.lease_expiry_ns = ToInt(row[16]);
  job.claims = static_cast<int>(ToInt(row[17]));
  return job;
}

absl::StatusOr<std::vector<JobRecord>> FromRows(const std::vector<Row>& rows) {
  std::vector<JobRecord> jobs;
  for (const Row& row : rows) {
    DON_ASSIGN_OR_RETURN(JobRecord job, FromRow(row));
    jobs.push_back(std::move(job));
  }
  return jobs;
}

class PostgresStore : public JobStore {
 public:
  explicit PostgresStore(std::unique_ptr<PgConnection> db) : db_(std::move(db)) {}

  bool shared() const override { return true; }

  absl::StatusOr<JobRecord> Insert(const JobRecord& job, bool* created) override {
    *created = false;
    const Param request_id = job.request_id.empty() ? Param() : Param(job.request_id);
    DON_ASSIGN_OR_RETURN(
        PgResult inserted,
        db_->Query(absl::StrCat("INSERT INTO jobs (id, type, state, request_id, params, progress, "
                                "progress_message, create_time_ns, route) "
                                "VALUES ($1, $2, $3, $4, $5, $6, $7, $8, $9) "
                                "ON CONFLICT (request_id) DO NOTHING RETURNING ",
                                kColumns),
                   {job.id, job.type, std::string(JobStateName(job.state)), request_id,
                    job.params, Double(job.progress), job.progress_message,
                    absl::StrCat(job.create_time_ns), job.route}));
    if (!inserted.rows.empty()) {
      *created = true;
      return FromRow(inserted.rows[0]);
    }
    // Another request with this request_id was first (possibly on another server).
    DON_ASSIGN_OR_RETURN(
        PgResult existing,
        db_->Query(absl::StrCat("SELECT ", kColumns, " FROM jobs WHERE request_id = $1"),
                   {job.request_id}));
    if (existing.rows.empty()) {
      return absl::InternalError(absl::StrCat("request_id \"", job.request_id,
                                              "\" conflicts but no job holds it"));
    }
    return FromRow(existing.rows[0]);
  }

  absl::StatusOr<JobRecord> Get(const std::string& id) override {
    DON_ASSIGN_OR_RETURN(
        PgResult result,
        db_->Query(absl::StrCat("SELECT ", kColumns, " FROM jobs WHERE id = $1"), {id}));
    if (result.rows.empty()) return absl::NotFoundError(absl::StrCat("job jobs/", id, " not found"));
    return FromRow(result.rows[0]);
  }

  absl::StatusOr<std::vector<JobRecord>> List(std::optional<JobState> state,
                                              int64_t before_sequence, int limit,
                                              const std::string& type) override {
    std::string sql =
        absl::StrCat("SELECT ", kColumns, " FROM jobs WHERE ($1::BIGINT = 0 OR sequence < $1)");
    std::vector<Param> params = {absl::StrCat(before_sequence)};
    if (state) {
      params.push_back(std::string(JobStateName(*state)));
      absl::StrAppend(&sql, " AND state = $", params.size());
    }
    if (!type.empty()) {
      params.push_back(type);
      absl::StrAppend(&sql, " AND type = $", params.size());
    }
    absl::StrAppend(&sql, " ORDER BY sequence DESC LIMIT ", limit);
    DON_ASSIGN_OR_RETURN(PgResult result, db_->Query(sql, params));
    return FromRows(result.rows);
  }

  absl::Status Update(const JobRecord& job) override {
    DON_ASSIGN_OR_RETURN(PgResult result, UpdateWhere(job, "", {}));
    if (result.changed != 1)
      return absl::NotFoundError(absl::StrCat("job jobs/", job.id, " not found"));
    return absl::OkStatus();
  }

  absl::Status UpdateIfState(const JobRecord& job, JobState expected) override {
    DON_ASSIGN_OR_RETURN(PgResult result,
                         UpdateWhere(job, " AND state = $10", {JobStateName(expected)}));
    if (result.changed == 1) return absl::OkStatus();
    DON_ASSIGN_OR_RETURN(const JobRecord stored, Get(job.id));
    return absl::FailedPreconditionError(absl::StrCat("job jobs/", job.id, " is ",
                                                      JobStateName(stored.state), ", not ",
                                                      JobStateName(expected)));
  }

  absl::StatusOr<std::optional<JobRecord>> OldestQueued(
      const std::set<std::string>& types) override {
    if (types.empty()) return std::nullopt;
    DON_ASSIGN_OR_RETURN(
        PgResult result,
        db_->Query(absl::StrCat("SELECT ", kColumns,
                                " FROM jobs WHERE state = 'QUEUED' AND type = ANY($1::TEXT[]) "
                                "ORDER BY sequence LIMIT 1"),
                   {ArrayLiteral(types)}));
    if (result.rows.empty()) return std::nullopt;
    DON_ASSIGN_OR_RETURN(JobRecord job, FromRow(result.rows[0]));
    return job;
  }

  absl::StatusOr<std::vector<JobRecord>> WithState(JobState state) override {
    DON_ASSIGN_OR_RETURN(
        PgResult result,
        db_->Query(absl::StrCat("SELECT ", kColumns, " FROM jobs WHERE state = $1 ORDER BY sequence"),
                   {std::string(JobStateName(state))}));
    return FromRows(result.rows);
  }

  absl::StatusOr<std::vector<JobCount>> CountByTypeAndState() override {
    DON_ASSIGN_OR_RETURN(
        PgResult result,
        db_->Query("SELECT type, state, COUNT(*) FROM jobs GROUP BY type, state "
                   "ORDER BY type, state"));
    std::vector<JobCount> counts;
    for (const Row& row : result.rows) {
      JobCount count;
      count.type = row[0];
      DON_ASSIGN_OR_RETURN(count.state, ParseJobState(row[1]));
      count.count = ToInt(row[2]);
      counts.push_back(std::move(count));
    }
    return counts;
  }

  absl::StatusOr<std::optional<JobRecord>> Claim(const std::set<std::string>& types,
                                                 const std::set<std::string>& routes,
                                                 const std::string& owner,
                                                 int64_t lease_ns) override {
    if (types.empty() || routes.empty()) return std::nullopt;
    // The inner SELECT locks the oldest claimable row, skipping rows other claims hold; under
    // READ COMMITTED a row that changed meanwhile is re-checked against its WHERE when locked.
    DON_ASSIGN_OR_RETURN(
        PgResult result,
        db_->Query(
            absl::StrCat("UPDATE jobs SET state = 'RUNNING', owner = $1, lease_expiry_ns = ",
                         kNowNs,
                         " + $2::BIGINT, start_time_ns = $3, claims = claims + 1 "
                         "WHERE sequence = (SELECT sequence FROM jobs WHERE state = 'QUEUED' "
                         "AND type = ANY($4::TEXT[]) AND route = ANY($5::TEXT[]) "
                         "ORDER BY sequence LIMIT 1 FOR UPDATE SKIP LOCKED) "
                         "AND state = 'QUEUED' RETURNING ",
                         kColumns),
            {owner, absl::StrCat(lease_ns), absl::StrCat(NowNs()), ArrayLiteral(types),
             ArrayLiteral(routes)}));
    if (result.rows.empty()) return std::nullopt;
    DON_ASSIGN_OR_RETURN(JobRecord job, FromRow(result.rows[0]));
    return job;
  }

  absl::Status Renew(const std::string& id, const std::string& owner, int64_t lease_ns) override {
    DON_ASSIGN_OR_RETURN(
        PgResult result,
        db_->Query(absl::StrCat("UPDATE jobs SET lease_expiry_ns = ", kNowNs,
                                " + $3::BIGINT WHERE id = $1 AND owner = $2 AND state = 'RUNNING'"),
                   {id, owner, absl::StrCat(lease_ns)}));
    if (result.changed != 1) return LostClaim(id, owner);
    return absl::OkStatus();
  }

  absl::Status UpdateClaimed(const JobRecord& job, const std::string& owner) override {
    DON_ASSIGN_OR_RETURN(PgResult result,
                         UpdateWhere(job, " AND state = 'RUNNING' AND owner = $10", {owner}));
    if (result.changed != 1) return LostClaim(job.id, owner);
    return absl::OkStatus();
  }

  absl::StatusOr<std::vector<JobRecord>> ExpiredLeases() override {
    DON_ASSIGN_OR_RETURN(
        PgResult result,
        db_->Query(absl::StrCat("SELECT ", kColumns,
                                " FROM jobs WHERE state = 'RUNNING' AND lease_expiry_ns < ", kNowNs,
                                " ORDER BY sequence")));
    return FromRows(result.rows);
  }

  absl::Status UpdateExpired(const JobRecord& job) override {
    DON_ASSIGN_OR_RETURN(
        PgResult result,
        UpdateWhere(job,
                    absl::StrCat(" AND state = 'RUNNING' AND owner = $10 AND lease_expiry_ns < ",
                                 kNowNs),
                    {job.owner}));
    if (result.changed != 1) {
      return absl::AbortedError(
          absl::StrCat("job jobs/", job.id, " was recovered or renewed meanwhile"));
    }
    return absl::OkStatus();
  }

  absl::Status CreateSchema() {
    // Servers starting together must not race on CREATE TABLE (pg_type unique violations):
    // one at a time, under a transaction-scoped advisory lock.
    DON_RETURN_IF_ERROR(db_->Query("BEGIN").status());
    absl::Status created = db_->Query("SELECT pg_advisory_xact_lock(8031)").status();
    if (created.ok()) created = db_->Query(kSchema).status();
    if (created.ok()) created = db_->Query(kIndex).status();
    DON_RETURN_IF_ERROR(db_->Query(created.ok() ? "COMMIT" : "ROLLBACK").status());
    return created;
  }

 private:
  // UPDATE of the mutable columns ($1..$9) with `condition` (it may use $10.. from `extra`).
  absl::StatusOr<PgResult> UpdateWhere(const JobRecord& job, const std::string& condition,
                                          const std::vector<std::string>& extra) {
    std::vector<Param> params = {job.id,
                                 std::string(JobStateName(job.state)),
                                 Double(job.progress),
                                 job.progress_message,
                                 absl::StrCat(job.error_code),
                                 job.error_message,
                                 job.result,
                                 absl::StrCat(job.start_time_ns),
                                 absl::StrCat(job.end_time_ns)};
    for (const std::string& value : extra) params.push_back(value);
    return db_->Query(
        absl::StrCat("UPDATE jobs SET state = $2, progress = $3, progress_message = $4, "
                     "error_code = $5, error_message = $6, result = $7, start_time_ns = $8, "
                     "end_time_ns = $9 WHERE id = $1",
                     condition),
        params);
  }

  // ABORTED saying why `owner` no longer holds job `id`.
  absl::Status LostClaim(const std::string& id, const std::string& owner) {
    absl::StatusOr<JobRecord> stored = Get(id);
    if (!stored.ok()) return stored.status();
    if (stored->state != JobState::kRunning) {
      return absl::AbortedError(absl::StrCat("job jobs/", id, " is ",
                                             JobStateName(stored->state), " now; ", owner,
                                             " no longer runs it"));
    }
    return absl::AbortedError(absl::StrCat("job jobs/", id, " was re-claimed by ", stored->owner,
                                           " after the lease of ", owner, " expired"));
  }

  std::unique_ptr<PgConnection> db_;
};

}  // namespace

bool IsPostgresUri(const std::string& spec) {
  return spec.rfind("postgresql://", 0) == 0 || spec.rfind("postgres://", 0) == 0;
}

absl::StatusOr<std::unique_ptr<JobStore>> PostgresJobStore::Create(
    const PostgresJobStoreOptions& options) {
  if (!IsPostgresUri(options.uri)) {
    return absl::InvalidArgumentError(absl::StrCat(
        "job store \"", UriWithoutPassword(options.uri),
        "\" is not a PostgreSQL URI (postgresql://USER@HOST:PORT/DATABASE)"));
  }
  DON_ASSIGN_OR_RETURN(std::unique_ptr<PgConnection> connection,
                       PgConnection::Open(options.uri, "job store"));
  auto store = std::make_unique<PostgresStore>(std::move(connection));
  DON_RETURN_IF_ERROR(store->CreateSchema());
  return std::unique_ptr<JobStore>(std::move(store));
}

}  // namespace don::server
