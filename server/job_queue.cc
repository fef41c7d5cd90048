#include "server/job_queue.h"

#include <algorithm>
#include <chrono>

#include "absl/strings/str_cat.h"
#include "core/common/openmp_pool.h"
#include "core/common/status_macros.h"
#include "server/log.h"
#include "server/resource_names.h"

namespace don::server {

int64_t NowNs() {
  return std::chrono::duration_cast<std::chrono::nanoseconds>(
             std::chrono::system_clock::now().time_since_epoch())
      .count();
}

absl::Status JobContext::ReportProgress(double fraction, const std::string& message) {
  const absl::Status updated = queue_->UpdateProgress(id_, fraction, message);
  if (stop_->load()) return absl::CancelledError(absl::StrCat("job jobs/", id_, " was stopped"));
  return updated;
}

bool JobContext::shutdown_requested() const {
  std::lock_guard<std::mutex> lock(queue_->mutex_);
  auto running = queue_->running_.find(id_);
  return queue_->shutting_down_ || (running != queue_->running_.end() && running->second.lost);
}

absl::Status JobContext::SetResult(const std::string& result) {
  return queue_->UpdateResult(id_, result);
}

absl::StatusOr<std::unique_ptr<JobQueue>> JobQueue::Create(
    JobStore* store, const std::map<std::string, int>& lanes, const QueueOptions& options) {
  if (lanes.empty()) return absl::InvalidArgumentError("job queue needs at least one lane");
  if (options.lease_ms < 300 || options.poll_ms < 10 || options.poll_ms > options.lease_ms) {
    return absl::InvalidArgumentError(
        absl::StrCat("job lease ", options.lease_ms, " ms and poll ", options.poll_ms,
                     " ms: the lease must be >= 300 ms and the poll in [10 ms, lease]"));
  }
  QueueOptions resolved = options;
  if (resolved.owner.empty()) resolved.owner = "local-" + NewId();
  std::unique_ptr<JobQueue> queue(new JobQueue(store, std::move(resolved)));
  for (const auto& [name, workers] : lanes) {
    if (workers < 1) {
      return absl::InvalidArgumentError(
          absl::StrCat("lane \"", name, "\" needs at least one worker, got ", workers));
    }
    queue->lanes_[name].workers = workers;
  }
  return queue;
}

JobQueue::~JobQueue() { Shutdown(); }

absl::Status JobQueue::RegisterType(const std::string& type, const JobTypeOptions& options,
                                    JobHandler handler) {
  std::lock_guard<std::mutex> lock(mutex_);
  DON_CHECK(!started_);
  auto lane = lanes_.find(options.lane);
  if (lane == lanes_.end()) {
    return absl::InvalidArgumentError(
        absl::StrCat("job type ", type, ": unknown lane \"", options.lane, "\""));
  }
  lane->second.types.insert(type);
  if (options.claim_first) lane->second.first_types.insert(type);
  types_[type] = {options, std::move(handler)};
  return absl::OkStatus();
}

absl::Status JobQueue::Recover(std::vector<JobRecord> left_running, bool shared) {
  for (JobRecord& job : left_running) {
    auto type = types_.find(job.type);
    const bool interrupt = type == types_.end() || type->second.first.interrupt_on_restart;
    const std::string dead_owner = job.owner;
    if (interrupt) {
      job.state = JobState::kInterrupted;
      job.end_time_ns = NowNs();
      job.error_code = static_cast<int>(absl::StatusCode::kAborted);
      job.error_message =
          shared ? "the server running this job stopped renewing its lease; robot jobs are not "
                   "resumed"
                 : "the server stopped while this job was running; robot jobs are not resumed";
    } else {
      job.state = JobState::kQueued;
      if (shared) job.progress_message = "its server stopped; resumes on the next free server";
    }
    if (shared) {
      // Another server may recover the same job at the same time: one of us wins.
      absl::Status updated = store_->UpdateExpired(job);
      if (absl::IsAborted(updated)) continue;
      DON_RETURN_IF_ERROR(updated);
    } else {
      DON_RETURN_IF_ERROR(store_->Update(job));
    }
    std::vector<std::pair<std::string, std::string>> fields = {
        {"job", MakeName("jobs", job.id)}, {"state", JobStateName(job.state)}};
    if (shared) fields.push_back({"dead_owner", dead_owner});
    LogEvent("job_recovered", fields);
  }
  return absl::OkStatus();
}

absl::Status JobQueue::Start() {
  if (store_->shared()) {
    // RUNNING jobs of other servers are theirs; only expired leases are recovered (here and
    // then every poll).
    DON_ASSIGN_OR_RETURN(std::vector<JobRecord> expired, store_->ExpiredLeases());
    DON_RETURN_IF_ERROR(Recover(std::move(expired), true));
  } else {
    DON_ASSIGN_OR_RETURN(std::vector<JobRecord> left_running,
                         store_->WithState(JobState::kRunning));
    DON_RETURN_IF_ERROR(Recover(std::move(left_running), false));
  }
  std::lock_guard<std::mutex> lock(mutex_);
  started_ = true;
  for (const auto& [name, lane] : lanes_) {
    for (int w = 0; w < lane.workers; ++w) {
      workers_.emplace_back([this, lane_name = name] { WorkerLoop(lane_name); });
    }
  }
  if (store_->shared()) maintenance_ = std::thread([this] { MaintenanceLoop(); });
  LogEvent("job_queue_started", {{"owner", options_.owner},
                                 {"shared", store_->shared() ? "true" : "false"},
                                 {"robot_route", options_.robot_route},
                                 {"lease_ms", absl::StrCat(options_.lease_ms)}});
  return absl::OkStatus();
}

void JobQueue::MaintenanceLoop() {
  const auto heartbeat = std::chrono::milliseconds(std::max(10, options_.lease_ms / 3));
  const auto poll = std::chrono::milliseconds(options_.poll_ms);
  auto next_heartbeat = std::chrono::steady_clock::now() + heartbeat;
  auto next_poll = std::chrono::steady_clock::now() + poll;
  const int64_t lease_ns = int64_t{options_.lease_ms} * 1000000;
  std::unique_lock<std::mutex> lock(mutex_);
  while (!maintenance_stop_) {
    maintenance_wake_.wait_until(lock, std::min(next_heartbeat, next_poll),
                                 [&] { return maintenance_stop_; });
    if (maintenance_stop_) break;
    const auto now = std::chrono::steady_clock::now();
    if (now >= next_heartbeat) {
      next_heartbeat = now + heartbeat;
      std::vector<std::string> ids;
      for (const auto& [id, running] : running_) {
        if (!running.lost) ids.push_back(id);
      }
      lock.unlock();
      for (const std::string& id : ids) {
        absl::Status renewed = store_->Renew(id, options_.owner, lease_ns);
        if (absl::IsAborted(renewed)) {
          LoseClaim(id, renewed);
        } else if (!renewed.ok()) {
          LogEvent("job_lease_renew_failed", {{"job", MakeName("jobs", id)},
                                              {"error", renewed.ToString()}},
                   LogLevel::kWarning);
        }
      }
      lock.lock();
    }
    if (now >= next_poll && !shutting_down_) {
      next_poll = now + poll;
      lock.unlock();
      absl::StatusOr<std::vector<JobRecord>> expired = store_->ExpiredLeases();
      if (!expired.ok()) {
        LogEvent("job_queue_error", {{"error", expired.status().ToString()}}, LogLevel::kError);
      } else if (!expired->empty()) {
        if (absl::Status recovered = Recover(std::move(*expired), true); !recovered.ok()) {
          LogEvent("job_queue_error", {{"error", recovered.ToString()}}, LogLevel::kError);
        }
      }
      // Other servers queue and change jobs without telling this process: watchers re-read and
      // idle workers look again.
      NotifyChange();
      work_available_.notify_all();
      lock.lock();
    }
  }
}

void JobQueue::LoseClaim(const std::string& id, const absl::Status& why) {
  // A cancel recorded by another server is a cancel here too (the handler discards its work);
  // anything else means another server owns the job now.
  absl::StatusOr<JobRecord> stored = store_->Get(id);
  const bool cancelled = stored.ok() && stored->state == JobState::kCancelled;
  {
    std::lock_guard<std::mutex> lock(mutex_);
    auto running = running_.find(id);
    if (running == running_.end() || running->second.lost) return;
    running->second.lost = !cancelled;
    running->second.cancelled = cancelled;
    running->second.stop->store(true);
  }
  LogEvent(cancelled ? "job_cancelled_elsewhere" : "job_claim_lost",
           {{"job", MakeName("jobs", id)}, {"owner", options_.owner}, {"why", why.ToString()}},
           cancelled ? LogLevel::kInfo : LogLevel::kWarning);
}

void JobQueue::Shutdown() {
  std::vector<std::thread> workers;
  {
    std::lock_guard<std::mutex> lock(mutex_);
    shutting_down_ = true;
    for (auto& [id, running] : running_) running.stop->store(true);
    workers.swap(workers_);
  }
  work_available_.notify_all();
  changed_.notify_all();
  // Leases stay renewed until the workers have written their jobs back.
  for (std::thread& worker : workers) worker.join();
  std::thread maintenance;
  {
    std::lock_guard<std::mutex> lock(mutex_);
    maintenance_stop_ = true;
    maintenance.swap(maintenance_);
  }
  maintenance_wake_.notify_all();
  if (maintenance.joinable()) maintenance.join();
}

absl::StatusOr<JobRecord> JobQueue::Submit(const std::string& type, const std::string& request_id,
                                           const std::string& params) {
  bool needs_robot = false;
  {
    std::lock_guard<std::mutex> lock(mutex_);
    auto known = types_.find(type);
    if (known == types_.end()) {
      return absl::InvalidArgumentError(absl::StrCat("unknown job type \"", type, "\""));
    }
    needs_robot = known->second.first.needs_robot;
    if (shutting_down_) return absl::UnavailableError("the server is shutting down");
  }
  JobRecord job;
  job.type = type;
  job.request_id = request_id;
  job.params = params;
  job.create_time_ns = NowNs();
  if (needs_robot) job.route = options_.robot_route;
  bool created = false;
  absl::StatusOr<JobRecord> inserted;
  // Ids are 64 random bits: a collision (with a job of any server) is all but impossible, and
  // is retried with a fresh id rather than failing the request.
  for (int attempt = 0; attempt < 3; ++attempt) {
    job.id = NewId();
    inserted = store_->Insert(job, &created);
    if (!absl::IsAlreadyExists(inserted.status())) break;
  }
  DON_ASSIGN_OR_RETURN(JobRecord stored, std::move(inserted));
  if (!created) {
    if (stored.type != type || stored.params != params) {
      return absl::AlreadyExistsError(
          absl::StrCat("request_id \"", request_id, "\" was already used by jobs/", stored.id,
                       " for a different request; use a new request_id for a new request"));
    }
    return stored;
  }
  LogEvent("job_queued", {{"job", MakeName("jobs", stored.id)}, {"type", type}});
  NotifyChange();
  work_available_.notify_all();
  return stored;
}

absl::StatusOr<JobRecord> JobQueue::Get(const std::string& id) { return store_->Get(id); }

absl::StatusOr<std::vector<JobRecord>> JobQueue::List(std::optional<JobState> state,
                                                      int64_t before_sequence, int limit,
                                                      const std::string& type) {
  return store_->List(state, before_sequence, limit, type);
}

absl::StatusOr<JobRecord> JobQueue::Cancel(const std::string& id) {
  std::unique_lock<std::mutex> lock(mutex_);
  DON_ASSIGN_OR_RETURN(JobRecord job, store_->Get(id));
  if (job.state == JobState::kCancelled) return job;
  if (IsTerminal(job.state)) {
    return absl::FailedPreconditionError(
        absl::StrCat("job jobs/", id, " already ended ", JobStateName(job.state)));
  }
  if (job.state == JobState::kQueued) {
    JobRecord cancelled = job;
    cancelled.state = JobState::kCancelled;
    cancelled.end_time_ns = NowNs();
    cancelled.error_code = static_cast<int>(absl::StatusCode::kCancelled);
    cancelled.error_message = "cancelled before it started";
    absl::Status updated = store_->UpdateIfState(cancelled, JobState::kQueued);
    if (updated.ok()) {
      lock.unlock();
      LogEvent("job_cancelled", {{"job", MakeName("jobs", id)}, {"was", "QUEUED"}});
      NotifyChange();
      return cancelled;
    }
    // Another server claimed it meanwhile (a shared store): cancel it as a running job.
    if (!absl::IsFailedPrecondition(updated)) return updated;
    DON_ASSIGN_OR_RETURN(job, store_->Get(id));
    if (job.state == JobState::kCancelled) return job;
    if (IsTerminal(job.state)) {
      return absl::FailedPreconditionError(
          absl::StrCat("job jobs/", id, " already ended ", JobStateName(job.state)));
    }
  }
  // Running here: ask it to stop; the worker records CANCELLED when the handler returns.
  auto running = running_.find(id);
  if (running != running_.end()) {
    running->second.cancelled = true;
    running->second.stop->store(true);
  } else if (store_->shared() && job.state == JobState::kRunning) {
    // Running on another server: CANCELLED now; its owner's next heartbeat, progress report or
    // finish fails the compare-and-set and stops it (server/job_store.h).
    JobRecord cancelled = job;
    cancelled.state = JobState::kCancelled;
    cancelled.end_time_ns = NowNs();
    cancelled.error_code = static_cast<int>(absl::StatusCode::kCancelled);
    cancelled.error_message = absl::StrCat("cancelled while running on ", job.owner);
    absl::Status updated = store_->UpdateIfState(cancelled, JobState::kRunning);
    lock.unlock();
    if (!updated.ok()) {
      // It ended (or was re-queued) meanwhile: report what it is now.
      DON_ASSIGN_OR_RETURN(JobRecord now, store_->Get(id));
      if (now.state == JobState::kCancelled) return now;
      if (IsTerminal(now.state)) {
        return absl::FailedPreconditionError(
            absl::StrCat("job jobs/", id, " already ended ", JobStateName(now.state)));
      }
      return absl::UnavailableError(absl::StrCat(
          "job jobs/", id, " changed while being cancelled (now ", JobStateName(now.state),
          "); try again"));
    }
    LogEvent("job_cancelled", {{"job", MakeName("jobs", id)}, {"was", "RUNNING"},
                               {"owner", job.owner}});
    NotifyChange();
    return cancelled;
  }
  lock.unlock();
  LogEvent("job_cancel_requested", {{"job", MakeName("jobs", id)}});
  return job;
}

uint64_t JobQueue::version() const {
  std::lock_guard<std::mutex> lock(mutex_);
  return version_;
}

uint64_t JobQueue::WaitForChange(uint64_t seen, int timeout_ms) {
  std::unique_lock<std::mutex> lock(mutex_);
  changed_.wait_for(lock, std::chrono::milliseconds(timeout_ms),
                    [&] { return version_ > seen || shutting_down_; });
  return version_;
}

void JobQueue::NotifyChange() {
  {
    std::lock_guard<std::mutex> lock(mutex_);
    ++version_;
  }
  changed_.notify_all();
}

void JobQueue::WorkerLoop(const std::string& lane_name) {
  const std::set<std::string> types = lanes_.at(lane_name).types;
  const std::set<std::string> first_types = lanes_.at(lane_name).first_types;
  const int64_t lease_ns = int64_t{options_.lease_ms} * 1000000;
  while (true) {
    std::optional<JobRecord> next;
    {
      std::unique_lock<std::mutex> lock(mutex_);
      std::set<std::string> routes = {""};
      if (!options_.robot_route.empty()) routes.insert(options_.robot_route);
      while (!shutting_down_) {
        // Claimed while holding the lock so that no other worker of this process takes it too
        // (a shared store's claim is atomic across processes on its own).
        absl::StatusOr<std::optional<JobRecord>> claimed = std::optional<JobRecord>();
        if (!first_types.empty()) {
          claimed = store_->Claim(first_types, routes, options_.owner, lease_ns);
        }
        if (claimed.ok() && !claimed->has_value()) {
          claimed = store_->Claim(types, routes, options_.owner, lease_ns);
        }
        if (!claimed.ok()) {
          LogEvent("job_queue_error", {{"error", claimed.status().ToString()}}, LogLevel::kError);
        } else if (claimed->has_value()) {
          next = std::move(**claimed);
          running_[next->id] = {std::make_shared<std::atomic<bool>>(false), false, false};
          break;
        }
        work_available_.wait_for(lock, std::chrono::seconds(1));
      }
      if (!next) return;  // shutting down
    }
    NotifyChange();
    RunJob(std::move(*next));
  }
}

void JobQueue::RunJob(JobRecord job) {
  const std::string name = MakeName("jobs", job.id);
  std::shared_ptr<std::atomic<bool>> stop;
  {
    std::lock_guard<std::mutex> lock(mutex_);
    stop = running_.at(job.id).stop;
  }
  LogEvent("job_started", {{"job", name}, {"type", job.type}});
  const JobHandler& handler = types_.at(job.type).second;
  JobContext context(this, job.id, job.params, stop);
  absl::Status status;
  try {
    // The OpenMP pool the job starts (fusion, training) ends with it and does not slow the next
    // job's parallel regions (core/common/openmp_pool.h).
    common::RunReleasingOpenMpPool([&] { status = handler(context); });
  } catch (const std::exception& e) {
    status = absl::InternalError(absl::StrCat("job handler threw: ", e.what()));
  }

  bool cancelled = false, shutting_down = false, lost = false;
  {
    std::lock_guard<std::mutex> lock(mutex_);
    cancelled = running_.at(job.id).cancelled;
    lost = running_.at(job.id).lost;
  }
  if (lost) {
    // Another server owns the job now; nothing of this run is recorded.
    {
      std::lock_guard<std::mutex> lock(mutex_);
      running_.erase(job.id);
    }
    LogEvent("job_abandoned", {{"job", name}, {"owner", options_.owner},
                               {"handler_status", status.ToString()}});
    NotifyChange();
    return;
  }
  absl::StatusOr<JobRecord> latest = store_->Get(job.id);
  if (latest.ok()) job = *latest;
  {
    // Read after the handler returned and before the final write, while the lease is still
    // renewed (the job stays in running_ until it is written).
    std::lock_guard<std::mutex> lock(mutex_);
    shutting_down = shutting_down_;
  }
  job.end_time_ns = NowNs();
  if (status.ok()) {
    job.state = JobState::kSucceeded;
    job.progress = 1.0;
  } else if (cancelled) {
    job.state = JobState::kCancelled;
    job.error_code = static_cast<int>(absl::StatusCode::kCancelled);
    job.error_message = "cancelled while running";
  } else if (shutting_down && stop->load() && !types_.at(job.type).first.interrupt_on_restart) {
    // Resumable: the next process runs it again from where the handler left it.
    job.state = JobState::kQueued;
    job.end_time_ns = 0;
    job.progress_message = "the server shut down; resumes when it restarts";
  } else if (shutting_down && stop->load()) {
    job.state = JobState::kInterrupted;
    job.error_code = static_cast<int>(absl::StatusCode::kAborted);
    job.error_message = "the server shut down while this job was running";
  } else {
    job.state = JobState::kFailed;
    job.error_code = static_cast<int>(status.code());
    job.error_message = std::string(status.message());
  }
  absl::Status update = store_->UpdateClaimed(job, options_.owner);
  {
    std::lock_guard<std::mutex> lock(mutex_);
    running_.erase(job.id);
  }
  if (absl::IsAborted(update)) {
    // Cancelled from another server (or re-claimed) while the handler finished: that state
    // stands.
    LogEvent("job_abandoned", {{"job", name}, {"owner", options_.owner},
                               {"would_be", JobStateName(job.state)},
                               {"why", update.ToString()}});
    NotifyChange();
    return;
  }
  if (!update.ok()) {
    LogEvent("job_queue_error", {{"job", name}, {"error", update.ToString()}}, LogLevel::kError);
  }
  const int64_t end_ns = job.end_time_ns != 0 ? job.end_time_ns : NowNs();
  LogEvent(job.state == JobState::kQueued ? "job_requeued" : "job_finished",
           {{"job", name},
            {"owner", options_.owner},
            {"state", JobStateName(job.state)},
            {"seconds", absl::StrCat((end_ns - job.start_time_ns) / 1e9)},
            {"error", job.error_message}});
  NotifyChange();
}

absl::Status JobQueue::UpdateProgress(const std::string& id, double fraction,
                                      const std::string& message) {
  DON_ASSIGN_OR_RETURN(JobRecord job, store_->Get(id));
  job.progress = std::clamp(fraction, 0.0, 1.0);
  job.progress_message = message;
  absl::Status updated = store_->UpdateClaimed(job, options_.owner);
  if (absl::IsAborted(updated)) LoseClaim(id, updated);
  DON_RETURN_IF_ERROR(updated);
  NotifyChange();
  return absl::OkStatus();
}

absl::Status JobQueue::UpdateResult(const std::string& id, const std::string& result) {
  DON_ASSIGN_OR_RETURN(JobRecord job, store_->Get(id));
  job.result = result;
  absl::Status updated = store_->UpdateClaimed(job, options_.owner);
  if (absl::IsAborted(updated)) LoseClaim(id, updated);
  DON_RETURN_IF_ERROR(updated);
  NotifyChange();
  return absl::OkStatus();
}

}  // namespace don::server
