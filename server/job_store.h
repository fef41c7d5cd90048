#pragma once
// Persistent job records: the JobStore interface and its embedded backend, SQLite (the `jobs`
// table of <data_dir>/don.db, one server per data directory). The shared backend, PostgreSQL
// (several servers on one queue), is server/postgres_job_store.h.
//
// The store only records; the JobQueue decides transitions. Params and results are opaque
// strings to it (the services store proto JSON). `request_id`, when not empty, is unique: a
// second Insert with the same request_id returns the first job instead (idempotent create).
//
// Claims and leases. A worker takes a queued job with Claim, which marks it RUNNING for an
// `owner` (one server process) until a lease expires; the owner renews the lease while the job
// runs (Renew) and writes the running job only through UpdateClaimed, a compare-and-set on
// (state RUNNING, owner): once another server re-claimed the job or a client cancelled it, the
// old owner's late progress, heartbeat or finish changes nothing (ABORTED). In a store that is
// not shared() (SQLite: one process) there is no other writer: leases are not recorded, Renew
// always succeeds and a job left RUNNING is recovered when the next process starts.
//
// Thread-safe.

#include <cstdint>
#include <memory>
#include <optional>
#include <set>
#include <string>
#include <vector>

#include "absl/status/statusor.h"
#include "server/sqlite_db.h"

namespace don::server {

enum class JobState { kQueued, kRunning, kSucceeded, kFailed, kCancelled, kInterrupted };

/// "QUEUED", "RUNNING", ... (the strings stored in the table).
const char* JobStateName(JobState state);
absl::StatusOr<JobState> ParseJobState(const std::string& name);
bool IsTerminal(JobState state);

struct JobRecord {
  std::string id;
  std::string type;  ///< e.g. "collect_scenes"
  JobState state = JobState::kQueued;
  std::string request_id;  ///< empty: none
  std::string params;      ///< the creating request (JSON)
  double progress = 0;     ///< 0..1
  std::string progress_message;
  int error_code = 0;  ///< absl::StatusCode value, 0 = none
  std::string error_message;
  std::string result;                                              ///< JSON, may be empty
  int64_t create_time_ns = 0, start_time_ns = 0, end_time_ns = 0;  ///< Unix time, 0 = not yet
  int64_t sequence = 0;  ///< insertion order (assigned by the store)
  /// Which servers may claim the job: "" any server, otherwise the route a server names in
  /// Claim (the robot's, for jobs that need one). Shared stores only; SQLite keeps none.
  std::string route;
  /// The server process that claimed it last ("" never claimed), and when its lease ends (Unix
  /// time of the database's clock, ns). Shared stores only.
  std::string owner;
  int64_t lease_expiry_ns = 0;
  /// How many times the job was claimed (> 1: it was resumed on a re-claim). Shared stores only.
  int claims = 0;
};

/// How many jobs of one type are in one state.
struct JobCount {
  std::string type;
  JobState state = JobState::kQueued;
  int64_t count = 0;
};

class JobStore {
 public:
  /// The SQLite store: uses (and creates if needed) the jobs table in `db`, which must outlive
  /// the store.
  static absl::StatusOr<std::unique_ptr<JobStore>> Create(SqliteDb* db);
  virtual ~JobStore() = default;

  /// Whether other processes share the store (then the queue claims with leases and recovers
  /// jobs whose lease expired, instead of every RUNNING job at its start).
  virtual bool shared() const { return false; }

  /// Inserts `job` (its id must be new: ALREADY_EXISTS naming the id otherwise), unless a job
  /// with the same non-empty request_id exists: then that job is returned and `*created` is
  /// false.
  virtual absl::StatusOr<JobRecord> Insert(const JobRecord& job, bool* created) = 0;
  /// NOT_FOUND naming the job.
  virtual absl::StatusOr<JobRecord> Get(const std::string& id) = 0;
  /// Newest first, with sequence < `before_sequence` (0: no bound), optionally one state only
  /// and one type only (`type` empty: all types).
  virtual absl::StatusOr<std::vector<JobRecord>> List(std::optional<JobState> state,
                                                      int64_t before_sequence, int limit,
                                                      const std::string& type = "") = 0;
  /// Rewrites the mutable columns (state, progress, error, result, times) of `job`
  /// unconditionally.
  virtual absl::Status Update(const JobRecord& job) = 0;
  /// Update only while the stored job is in state `expected` (FAILED_PRECONDITION naming the
  /// job otherwise, e.g. a queued job another server claimed meanwhile).
  virtual absl::Status UpdateIfState(const JobRecord& job, JobState expected) = 0;
  /// The oldest queued job whose type is one of `types`, if any.
  virtual absl::StatusOr<std::optional<JobRecord>> OldestQueued(
      const std::set<std::string>& types) = 0;
  /// All jobs in `state` (oldest first).
  virtual absl::StatusOr<std::vector<JobRecord>> WithState(JobState state) = 0;
  /// The number of jobs of each (type, state) pair that has any (one query; for metrics).
  virtual absl::StatusOr<std::vector<JobCount>> CountByTypeAndState() = 0;

  /// Atomically takes the oldest queued job whose type is one of `types` and whose route is one
  /// of `routes` (include "" for jobs any server may run): it becomes RUNNING, owned by `owner`
  /// with a lease of `lease_ns`, started now. nullopt when there is none (no other claim waits
  /// on it: rows other claims hold are skipped).
  virtual absl::StatusOr<std::optional<JobRecord>> Claim(const std::set<std::string>& types,
                                                         const std::set<std::string>& routes,
                                                         const std::string& owner,
                                                         int64_t lease_ns) = 0;
  /// Extends the lease of a job `owner` runs to `lease_ns` from now; ABORTED if the job is no
  /// longer RUNNING for `owner` (cancelled, or re-claimed after the lease expired).
  virtual absl::Status Renew(const std::string& id, const std::string& owner,
                             int64_t lease_ns) = 0;
  /// Update of a job `owner` runs, only while it is RUNNING for `owner` (ABORTED otherwise).
  virtual absl::Status UpdateClaimed(const JobRecord& job, const std::string& owner) = 0;
  /// RUNNING jobs whose lease has expired (their server stopped renewing it), oldest first.
  /// Always empty for a store that is not shared().
  virtual absl::StatusOr<std::vector<JobRecord>> ExpiredLeases() = 0;
  /// Update of a job ExpiredLeases returned, only while it is still RUNNING for the same owner
  /// with an expired lease (ABORTED otherwise: another server recovered it first).
  virtual absl::Status UpdateExpired(const JobRecord& job) = 0;
};

}  // namespace don::server
