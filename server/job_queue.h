#pragma once
// The persistent job queue: jobs recorded in a JobStore, run by worker threads.
//
// Each job type belongs to a lane; a lane has a fixed number of worker threads, so a lane with
// one worker runs its jobs one at a time, in submission order (the "robot" lane). A job runs as
// a handler function given a JobContext; the handler reports progress (which also tells it
// whether it was cancelled) and returns OK or an error.
//
// States: QUEUED -> RUNNING -> SUCCEEDED | FAILED | CANCELLED. Cancel() moves a queued job to
// CANCELLED at once and asks a running one to stop (its next ReportProgress returns CANCELLED).
// On restart (Start()), a job left RUNNING by a previous process becomes INTERRUPTED if its type
// says `interrupt_on_restart` (robot work is never resumed) or QUEUED again otherwise (training:
// its handler resumes from a checkpoint). On Shutdown(), running jobs are asked to stop; they
// end INTERRUPTED, or QUEUED again if their type is not `interrupt_on_restart`, so that the next
// process resumes them.
//
// Thread-safe.

#include <atomic>
#include <condition_variable>
#include <cstdint>
#include <functional>
#include <map>
#include <memory>
#include <mutex>
#include <optional>
#include <set>
#include <string>
#include <thread>
#include <vector>

#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "server/job_store.h"

namespace don::server {

/// What a running handler sees of its job.
class JobContext {
 public:
  const std::string& id() const { return id_; }
  const std::string& params() const { return params_; }
  /// Records progress (0..1 and a message) and returns CANCELLED if the job should stop.
  absl::Status ReportProgress(double fraction, const std::string& message);
  /// Whether the job was asked to stop (cancel or shutdown).
  bool stop_requested() const { return stop_->load(); }
  /// Whether the stop (if any) comes from the queue shutting down, or from losing the job to
  /// another server, rather than a cancel: a resumable job then keeps what it needs to resume.
  bool shutdown_requested() const;
  /// Records (and persists) the job's result so far; it stays even if the job later fails.
  absl::Status SetResult(const std::string& result);

 private:
  friend class JobQueue;
  JobContext(class JobQueue* queue, std::string id, std::string params,
             std::shared_ptr<std::atomic<bool>> stop)
      : queue_(queue), id_(std::move(id)), params_(std::move(params)), stop_(std::move(stop)) {}
  class JobQueue* queue_;
  std::string id_;
  std::string params_;
  std::shared_ptr<std::atomic<bool>> stop_;
};

using JobHandler = std::function<absl::Status(JobContext& context)>;

struct JobTypeOptions {
  std::string lane = "default";
  /// A job left RUNNING by a previous process becomes INTERRUPTED (true) or QUEUED (false).
  bool interrupt_on_restart = true;
  /// The job runs on this server's robot: with a shared store only the server whose
  /// QueueOptions::robot_route it was submitted with claims it.
  bool needs_robot = false;
  /// An idle worker of the lane claims queued jobs of this type before any other type's (the
  /// ranks of a data-parallel training job that already runs, server/training_runner.h, go
  /// before a training job that would wait for ranks of its own).
  bool claim_first = false;
};

struct QueueOptions {
  /// This process in claims (JobRecord::owner); unique among the servers of a shared store.
  /// Empty: "local-" + a random id.
  std::string owner;
  /// The route of this server's robot ("robot:" + its id); jobs of `needs_robot` types get it
  /// and this server claims them. Empty: such jobs take route "" (any server).
  std::string robot_route;
  /// Shared stores: how long a claim holds without a heartbeat, and how often the queue renews
  /// leases, recovers expired ones and polls for jobs other servers queued.
  int lease_ms = 15000;
  int poll_ms = 1000;
};

class JobQueue {
 public:
  /// `lanes`: lane name -> worker threads (>= 1). The store must outlive the queue.
  static absl::StatusOr<std::unique_ptr<JobQueue>> Create(JobStore* store,
                                                          const std::map<std::string, int>& lanes,
                                                          const QueueOptions& options = {});
  ~JobQueue();

  /// Registers a job type (before Start).
  absl::Status RegisterType(const std::string& type, const JobTypeOptions& options,
                            JobHandler handler);
  /// Recovers jobs of a previous process and starts the workers.
  absl::Status Start();
  /// Asks running jobs to stop (they end INTERRUPTED) and joins the workers. Idempotent.
  void Shutdown();

  /// Creates a queued job, or returns the job that an earlier call with the same non-empty
  /// request_id created (ALREADY_EXISTS if that call had other params).
  absl::StatusOr<JobRecord> Submit(const std::string& type, const std::string& request_id,
                                   const std::string& params);
  absl::StatusOr<JobRecord> Get(const std::string& id);
  absl::StatusOr<std::vector<JobRecord>> List(std::optional<JobState> state,
                                              int64_t before_sequence, int limit,
                                              const std::string& type = "");
  /// See the file comment. FAILED_PRECONDITION for a job that already ended otherwise.
  absl::StatusOr<JobRecord> Cancel(const std::string& id);

  /// Jobs by type and state (JobStore::CountByTypeAndState).
  absl::StatusOr<std::vector<JobCount>> Counts() { return store_->CountByTypeAndState(); }

  /// This process's owner id in claims (QueueOptions::owner).
  const std::string& owner() const { return options_.owner; }
  /// Whether other servers share the job store (JobStore::shared).
  bool shared() const { return store_->shared(); }

  /// A counter that increases whenever any job changes (with a shared store, also every
  /// poll_ms, since other servers change jobs too).
  uint64_t version() const;
  /// Waits until version() exceeds `seen` or `timeout_ms` passes; returns version().
  uint64_t WaitForChange(uint64_t seen, int timeout_ms);

 private:
  friend class JobContext;
  struct Lane {
    int workers = 1;
    std::set<std::string> types;
    std::set<std::string> first_types;  // of `types`, those with claim_first
  };
  struct Running {
    std::shared_ptr<std::atomic<bool>> stop;
    bool cancelled = false;  // stop came from Cancel (not Shutdown)
    bool lost = false;       // the claim went to another server (or the job was cancelled there)
  };

  JobQueue(JobStore* store, QueueOptions options) : store_(store), options_(std::move(options)) {}
  void WorkerLoop(const std::string& lane);
  /// Shared stores: renews leases, recovers expired ones, wakes the workers.
  void MaintenanceLoop();
  /// Recovers jobs a previous process (or, with a shared store, a dead server) left RUNNING.
  absl::Status Recover(std::vector<JobRecord> left_running, bool shared);
  /// The claim on `id` failed: stop its handler and drop its result.
  void LoseClaim(const std::string& id, const absl::Status& why);
  void RunJob(JobRecord job);
  absl::Status UpdateProgress(const std::string& id, double fraction, const std::string& message);
  absl::Status UpdateResult(const std::string& id, const std::string& result);
  void NotifyChange();

  JobStore* store_;
  const QueueOptions options_;
  std::map<std::string, Lane> lanes_;
  std::map<std::string, std::pair<JobTypeOptions, JobHandler>> types_;

  mutable std::mutex mutex_;
  std::condition_variable work_available_;
  std::condition_variable changed_;
  uint64_t version_ = 0;
  bool started_ = false;
  bool shutting_down_ = false;
  std::map<std::string, Running> running_;  // by job id
  std::vector<std::thread> workers_;
  std::thread maintenance_;
  bool maintenance_stop_ = false;  // set once the workers have stopped
  std::condition_variable maintenance_wake_;
};

/// Unix time now, nanoseconds.
int64_t NowNs();

}  // namespace don::server
