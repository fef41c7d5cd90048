#pragma once
// Persistent job records in SQLite (the `jobs` table of <data_dir>/don.db).
//
// The store only records; the JobQueue decides transitions. Params and results are opaque
// strings to it (the services store proto JSON). `request_id`, when not empty, is unique: a
// second Insert with the same request_id returns the first job instead (idempotent create).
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
};

/// How many jobs of one type are in one state.
struct JobCount {
  std::string type;
  JobState state = JobState::kQueued;
  int64_t count = 0;
};

class JobStore {
 public:
  /// Uses (and creates if needed) the jobs table in `db`, which must outlive the store.
  static absl::StatusOr<std::unique_ptr<JobStore>> Create(SqliteDb* db);

  /// Inserts `job` (its id must be new), unless a job with the same non-empty request_id exists:
  /// then that job is returned and `*created` is false.
  absl::StatusOr<JobRecord> Insert(const JobRecord& job, bool* created);
  /// NOT_FOUND naming the job.
  absl::StatusOr<JobRecord> Get(const std::string& id);
  /// Newest first, with sequence < `before_sequence` (0: no bound), optionally one state only
  /// and one type only (`type` empty: all types).
  absl::StatusOr<std::vector<JobRecord>> List(std::optional<JobState> state,
                                              int64_t before_sequence, int limit,
                                              const std::string& type = "");
  /// Rewrites the mutable columns (state, progress, error, result, times) of `job`.
  absl::Status Update(const JobRecord& job);
  /// The oldest queued job whose type is one of `types`, if any.
  absl::StatusOr<std::optional<JobRecord>> OldestQueued(const std::set<std::string>& types);
  /// All jobs in `state` (oldest first).
  absl::StatusOr<std::vector<JobRecord>> WithState(JobState state);
  /// The number of jobs of each (type, state) pair that has any (one query; for metrics).
  absl::StatusOr<std::vector<JobCount>> CountByTypeAndState();

 private:
  explicit JobStore(SqliteDb* db) : db_(db) {}
  SqliteDb* db_;
};

}  // namespace don::server
