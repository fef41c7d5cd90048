#include "server/job_store.h"

#include "absl/strings/str_cat.h"
#include "absl/strings/str_join.h"
#include "core/common/status_macros.h"
#include "server/job_queue.h"  // NowNs

namespace don::server {
namespace {

constexpr char kColumns[] =
    "id, type, state, request_id, params, progress, progress_message, error_code, "
    "error_message, result, create_time_ns, start_time_ns, end_time_ns, sequence";

absl::StatusOr<JobRecord> FromRow(const SqlRow& row) {
  JobRecord job;
  job.id = SqlText(row[0]);
  job.type = SqlText(row[1]);
  DON_ASSIGN_OR_RETURN(job.state, ParseJobState(SqlText(row[2])));
  job.request_id = SqlText(row[3]);
  job.params = SqlText(row[4]);
  job.progress = SqlDouble(row[5]);
  job.progress_message = SqlText(row[6]);
  job.error_code = static_cast<int>(SqlInt(row[7]));
  job.error_message = SqlText(row[8]);
  job.result = SqlText(row[9]);
  job.create_time_ns = SqlInt(row[10]);
  job.start_time_ns = SqlInt(row[11]);
  job.end_time_ns = SqlInt(row[12]);
  job.sequence = SqlInt(row[13]);
  return job;
}

absl::StatusOr<std::vector<JobRecord>> FromRows(const std::vector<SqlRow>& rows) {
  std::vector<JobRecord> jobs;
  for (const SqlRow& row : rows) {
    DON_ASSIGN_OR_RETURN(JobRecord job, FromRow(row));
    jobs.push_back(std::move(job));
  }
  return jobs;
}

// The embedded store: one process per database, so claims need no lease (see job_store.h).
class SqliteJobStore : public JobStore {
 public:
  explicit SqliteJobStore(SqliteDb* db) : db_(db) {}

  absl::StatusOr<JobRecord> Insert(const JobRecord& job, bool* created) override;
  absl::StatusOr<JobRecord> Get(const std::string& id) override;
  absl::StatusOr<std::vector<JobRecord>> List(std::optional<JobState> state,
                                              int64_t before_sequence, int limit,
                                              const std::string& type) override;
  absl::Status Update(const JobRecord& job) override;
  absl::Status UpdateIfState(const JobRecord& job, JobState expected) override;
  absl::StatusOr<std::optional<JobRecord>> OldestQueued(
      const std::set<std::string>& types) override;
  absl::StatusOr<std::vector<JobRecord>> WithState(JobState state) override;
  absl::StatusOr<std::vector<JobCount>> CountByTypeAndState() override;

  absl::StatusOr<std::optional<JobRecord>> Claim(const std::set<std::string>& types,
                                                 const std::set<std::string>& routes,
                                                 const std::string& owner,
                                                 int64_t lease_ns) override;
  absl::Status Renew(const std::string&, const std::string&, int64_t) override {
    return absl::OkStatus();
  }
  // One process: the queue is the only writer of a running job.
  absl::Status UpdateClaimed(const JobRecord& job, const std::string&) override {
    return Update(job);
  }
  absl::StatusOr<std::vector<JobRecord>> ExpiredLeases() override {
    return std::vector<JobRecord>();
  }
  absl::Status UpdateExpired(const JobRecord& job) override { return Update(job); }

 private:
  SqliteDb* db_;
};

}  // namespace

const char* JobStateName(JobState state) {
  switch (state) {
    case JobState::kQueued:
      return "QUEUED";
    case JobState::kRunning:
      return "RUNNING";
    case JobState::kSucceeded:
      return "SUCCEEDED";
    case JobState::kFailed:
      return "FAILED";
    case JobState::kCancelled:
      return "CANCELLED";
    case JobState::kInterrupted:
      return "INTERRUPTED";
  }
  return "?";
}

absl::StatusOr<JobState> ParseJobState(const std::string& name) {
  for (JobState state : {JobState::kQueued, JobState::kRunning, JobState::kSucceeded,
                         JobState::kFailed, JobState::kCancelled, JobState::kInterrupted}) {
    if (name == JobStateName(state)) return state;
  }
  return absl::DataLossError(absl::StrCat("jobs table holds an unknown state \"", name, "\""));
}

bool IsTerminal(JobState state) {
  return state != JobState::kQueued && state != JobState::kRunning;
}

absl::StatusOr<std::unique_ptr<JobStore>> JobStore::Create(SqliteDb* db) {
  DON_RETURN_IF_ERROR(db->Exec(R"sql(
    CREATE TABLE IF NOT EXISTS jobs (
      sequence INTEGER PRIMARY KEY AUTOINCREMENT,
      id TEXT NOT NULL UNIQUE,
      type TEXT NOT NULL,
      state TEXT NOT NULL CHECK (state IN ('QUEUED', 'RUNNING', 'SUCCEEDED', 'FAILED',
                                           'CANCELLED', 'INTERRUPTED')),
      request_id TEXT UNIQUE,  -- NULL when the client gave none
      params TEXT NOT NULL,
      progress REAL NOT NULL DEFAULT 0,
      progress_message TEXT NOT NULL DEFAULT '',
      error_code INTEGER NOT NULL DEFAULT 0,
      error_message TEXT NOT NULL DEFAULT '',
      result TEXT NOT NULL DEFAULT '',
      create_time_ns INTEGER NOT NULL,
      start_time_ns INTEGER NOT NULL DEFAULT 0,
      end_time_ns INTEGER NOT NULL DEFAULT 0);
    CREATE INDEX IF NOT EXISTS jobs_by_state ON jobs (state, sequence);
  )sql"));
  return std::unique_ptr<JobStore>(new SqliteJobStore(db));
}

absl::StatusOr<JobRecord> SqliteJobStore::Insert(const JobRecord& job, bool* created) {
  std::lock_guard<std::recursive_mutex> lock(db_->mutex());
  *created = false;
  if (!job.request_id.empty()) {
    DON_ASSIGN_OR_RETURN(
        auto rows, db_->Query(absl::StrCat("SELECT ", kColumns, " FROM jobs WHERE request_id = ?1"),
                              {job.request_id}));
    if (!rows.empty()) return FromRow(rows[0]);
  }
  SqlValue request_id = job.request_id.empty() ? SqlValue(nullptr) : SqlValue(job.request_id);
  DON_RETURN_IF_ERROR(
      db_->Query("INSERT INTO jobs (id, type, state, request_id, params, progress, "
                 "progress_message, create_time_ns) VALUES (?1, ?2, ?3, ?4, ?5, ?6, ?7, ?8)",
                 {job.id, job.type, std::string(JobStateName(job.state)), request_id, job.params,
                  job.progress, job.progress_message, job.create_time_ns})
          .status());
  *created = true;
  return Get(job.id);
}

absl::StatusOr<JobRecord> SqliteJobStore::Get(const std::string& id) {
  DON_ASSIGN_OR_RETURN(
      auto rows, db_->Query(absl::StrCat("SELECT ", kColumns, " FROM jobs WHERE id = ?1"), {id}));
  if (rows.empty()) return absl::NotFoundError(absl::StrCat("job jobs/", id, " not found"));
  return FromRow(rows[0]);
}

absl::StatusOr<std::vector<JobRecord>> SqliteJobStore::List(std::optional<JobState> state,
                                                      int64_t before_sequence, int limit,
                                                      const std::string& type) {
  std::string sql = absl::StrCat("SELECT ", kColumns, " FROM jobs WHERE (?1 = 0 OR sequence < ?1)");
  std::vector<SqlValue> params = {before_sequence};
  if (state) {
    params.push_back(std::string(JobStateName(*state)));
    absl::StrAppend(&sql, " AND state = ?", params.size());
  }
  if (!type.empty()) {
    params.push_back(type);
    absl::StrAppend(&sql, " AND type = ?", params.size());
  }
  absl::StrAppend(&sql, " ORDER BY sequence DESC LIMIT ", limit);
  DON_ASSIGN_OR_RETURN(auto rows, db_->Query(sql, params));
  return FromRows(rows);
}

absl::Status SqliteJobStore::Update(const JobRecord& job) {
  std::lock_guard<std::recursive_mutex> lock(db_->mutex());
  DON_RETURN_IF_ERROR(
      db_->Query("UPDATE jobs SET state = ?2, progress = ?3, progress_message = ?4, "
                 "error_code = ?5, error_message = ?6, result = ?7, start_time_ns = ?8, "
                 "end_time_ns = ?9 WHERE id = ?1",
                 {job.id, std::string(JobStateName(job.state)), job.progress, job.progress_message,
                  static_cast<int64_t>(job.error_code), job.error_message, job.result,
                  job.start_time_ns, job.end_time_ns})
          .status());
  if (db_->Changes() != 1)
    return absl::NotFoundError(absl::StrCat("job jobs/", job.id, " not found"));
  return absl::OkStatus();
}

absl::Status SqliteJobStore::UpdateIfState(const JobRecord& job, JobState expected) {
  std::lock_guard<std::recursive_mutex> lock(db_->mutex());
  DON_ASSIGN_OR_RETURN(const JobRecord stored, Get(job.id));
  if (stored.state != expected) {
    return absl::FailedPreconditionError(absl::StrCat("job jobs/", job.id, " is ",
                                                      JobStateName(stored.state), ", not ",
                                                      JobStateName(expected)));
  }
  return Update(job);
}

absl::StatusOr<std::optional<JobRecord>> SqliteJobStore::Claim(
    const std::set<std::string>& types, const std::set<std::string>&, const std::string& owner,
    int64_t) {
  std::lock_guard<std::recursive_mutex> lock(db_->mutex());
  DON_ASSIGN_OR_RETURN(std::optional<JobRecord> next, OldestQueued(types));
  if (!next) return std::nullopt;
  next->state = JobState::kRunning;
  next->start_time_ns = NowNs();
  next->owner = owner;
  DON_RETURN_IF_ERROR(Update(*next));
  return next;
}

absl::StatusOr<std::optional<JobRecord>> SqliteJobStore::OldestQueued(
    const std::set<std::string>& types) {
  if (types.empty()) return std::nullopt;
  std::vector<SqlValue> params;
  std::vector<std::string> placeholders;
  for (const std::string& type : types) {
    params.push_back(type);
    placeholders.push_back(absl::StrCat("?", params.size()));
  }
  DON_ASSIGN_OR_RETURN(
      auto rows,
      db_->Query(
          absl::StrCat("SELECT ", kColumns, " FROM jobs WHERE state = 'QUEUED' AND type IN (",
                       absl::StrJoin(placeholders, ", "), ") ORDER BY sequence LIMIT 1"),
          params));
  if (rows.empty()) return std::nullopt;
  DON_ASSIGN_OR_RETURN(JobRecord job, FromRow(rows[0]));
  return job;
}

absl::StatusOr<std::vector<JobRecord>> SqliteJobStore::WithState(JobState state) {
  DON_ASSIGN_OR_RETURN(
      auto rows,
      db_->Query(absl::StrCat("SELECT ", kColumns, " FROM jobs WHERE state = ?1 ORDER BY sequence"),
                 {std::string(JobStateName(state))}));
  return FromRows(rows);
}

absl::StatusOr<std::vector<JobCount>> SqliteJobStore::CountByTypeAndState() {
  DON_ASSIGN_OR_RETURN(
      auto rows,
      db_->Query("SELECT type, state, COUNT(*) FROM jobs GROUP BY type, state ORDER BY type, state"));
  std::vector<JobCount> counts;
  for (const SqlRow& row : rows) {
    JobCount count;
    count.type = SqlText(row[0]);
    DON_ASSIGN_OR_RETURN(count.state, ParseJobState(SqlText(row[1])));
    count.count = SqlInt(row[2]);
    counts.push_back(std::move(count));
  }
  return counts;
}

}  // namespace don::server
