#include "server/job_queue.h"

#include <algorithm>
#include <chrono>

#include "absl/strings/str_cat.h"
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
  DON_RETURN_IF_ERROR(queue_->UpdateProgress(id_, fraction, message));
  if (stop_->load()) return absl::CancelledError(absl::StrCat("job jobs/", id_, " was stopped"));
  return absl::OkStatus();
}

bool JobContext::shutdown_requested() const {
  std::lock_guard<std::mutex> lock(queue_->mutex_);
  return queue_->shutting_down_;
}

absl::Status JobContext::SetResult(const std::string& result) {
  return queue_->UpdateResult(id_, result);
}

absl::StatusOr<std::unique_ptr<JobQueue>> JobQueue::Create(
    JobStore* store, const std::map<std::string, int>& lanes) {
  if (lanes.empty()) return absl::InvalidArgumentError("job queue needs at least one lane");
  std::unique_ptr<JobQueue> queue(new JobQueue(store));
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
  types_[type] = {options, std::move(handler)};
  return absl::OkStatus();
}

absl::Status JobQueue::Start() {
  DON_ASSIGN_OR_RETURN(std::vector<JobRecord> left_running, store_->WithState(JobState::kRunning));
  for (JobRecord& job : left_running) {
    auto type = types_.find(job.type);
    const bool interrupt = type == types_.end() || type->second.first.interrupt_on_restart;
    if (interrupt) {
      job.state = JobState::kInterrupted;
      job.end_time_ns = NowNs();
      job.error_code = static_cast<int>(absl::StatusCode::kAborted);
      job.error_message =
          "the server stopped while this job was running; robot jobs are not resumed";
    } else {
      job.state = JobState::kQueued;
    }
    DON_RETURN_IF_ERROR(store_->Update(job));
    LogEvent("job_recovered",
             {{"job", MakeName("jobs", job.id)}, {"state", JobStateName(job.state)}});
  }
  std::lock_guard<std::mutex> lock(mutex_);
  started_ = true;
  for (const auto& [name, lane] : lanes_) {
    for (int w = 0; w < lane.workers; ++w) {
      workers_.emplace_back([this, lane_name = name] { WorkerLoop(lane_name); });
    }
  }
  return absl::OkStatus();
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
  for (std::thread& worker : workers) worker.join();
}

absl::StatusOr<JobRecord> JobQueue::Submit(const std::string& type, const std::string& request_id,
                                           const std::string& params) {
  {
    std::lock_guard<std::mutex> lock(mutex_);
    if (types_.count(type) == 0) {
      return absl::InvalidArgumentError(absl::StrCat("unknown job type \"", type, "\""));
    }
    if (shutting_down_) return absl::UnavailableError("the server is shutting down");
  }
  JobRecord job;
  job.id = NewId();
  job.type = type;
  job.request_id = request_id;
  job.params = params;
  job.create_time_ns = NowNs();
  bool created = false;
  DON_ASSIGN_OR_RETURN(JobRecord stored, store_->Insert(job, &created));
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
    job.state = JobState::kCancelled;
    job.end_time_ns = NowNs();
    job.error_code = static_cast<int>(absl::StatusCode::kCancelled);
    job.error_message = "cancelled before it started";
    DON_RETURN_IF_ERROR(store_->Update(job));
    lock.unlock();
    LogEvent("job_cancelled", {{"job", MakeName("jobs", id)}, {"was", "QUEUED"}});
    NotifyChange();
    return job;
  }
  // Running: ask it to stop; the worker records CANCELLED when the handler returns.
  auto running = running_.find(id);
  if (running != running_.end()) {
    running->second.cancelled = true;
    running->second.stop->store(true);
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
  while (true) {
    std::optional<JobRecord> next;
    {
      std::unique_lock<std::mutex> lock(mutex_);
      while (!shutting_down_) {
        absl::StatusOr<std::optional<JobRecord>> queued = store_->OldestQueued(types);
        if (!queued.ok()) {
          LogEvent("job_queue_error", {{"error", queued.status().ToString()}}, LogLevel::kError);
        } else if (queued->has_value()) {
          next = std::move(**queued);
          // Claim it while holding the lock so that no other worker takes it too.
          next->state = JobState::kRunning;
          next->start_time_ns = NowNs();
          if (absl::Status status = store_->Update(*next); !status.ok()) {
            LogEvent("job_queue_error", {{"error", status.ToString()}}, LogLevel::kError);
            next.reset();
          } else {
            running_[next->id] = {std::make_shared<std::atomic<bool>>(false), false};
            break;
          }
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
    status = handler(context);
  } catch (const std::exception& e) {
    status = absl::InternalError(absl::StrCat("job handler threw: ", e.what()));
  }

  bool cancelled = false, shutting_down = false;
  {
    std::lock_guard<std::mutex> lock(mutex_);
    cancelled = running_.at(job.id).cancelled;
    shutting_down = shutting_down_;
    running_.erase(job.id);
  }
  absl::StatusOr<JobRecord> latest = store_->Get(job.id);
  if (latest.ok()) job = *latest;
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
  if (absl::Status update = store_->Update(job); !update.ok()) {
    LogEvent("job_queue_error", {{"job", name}, {"error", update.ToString()}}, LogLevel::kError);
  }
  const int64_t end_ns = job.end_time_ns != 0 ? job.end_time_ns : NowNs();
  LogEvent(job.state == JobState::kQueued ? "job_requeued" : "job_finished",
           {{"job", name},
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
  DON_RETURN_IF_ERROR(store_->Update(job));
  NotifyChange();
  return absl::OkStatus();
}

absl::Status JobQueue::UpdateResult(const std::string& id, const std::string& result) {
  DON_ASSIGN_OR_RETURN(JobRecord job, store_->Get(id));
  job.result = result;
  DON_RETURN_IF_ERROR(store_->Update(job));
  NotifyChange();
  return absl::OkStatus();
}

}  // namespace don::server
