#pragma once
// don.v1.JobService: translates requests and delegates to the JobQueue.

#include <atomic>
#include <optional>
#include <string>

#include "proto/don/v1/jobs.grpc.pb.h"
#include "server/job_queue.h"
#include "server/stream_limiter.h"

namespace don::server {

/// The API view of a stored job.
v1::Job JobToProto(const JobRecord& job);

/// A job state from the API (nullopt for JOB_STATE_UNSPECIFIED or an unknown value).
std::optional<JobState> JobStateFromProto(v1::JobState state);

/// Streams job `id` to `writer`: its current state, then each change, until a terminal state
/// (OK), the client leaves (CANCELLED) or `stopping` turns true (UNAVAILABLE). Shared by
/// JobService.WatchJob and TrainingService.WatchTraining.
grpc::Status StreamJobUpdates(JobQueue& queue, const std::atomic<bool>& stopping,
                              grpc::ServerContext* context, const std::string& id,
                              grpc::ServerWriter<v1::Job>* writer);

class JobServiceImpl final : public v1::JobService::Service {
 public:
  /// All pointers must outlive the service. `stopping` turns true when the server shuts down,
  /// so that WatchJob streams end. `watch_streams` caps WatchJob streams (shared with
  /// WatchTraining).
  JobServiceImpl(JobQueue* queue, const std::atomic<bool>* stopping, StreamLimiter* watch_streams)
      : queue_(queue), stopping_(stopping), watch_streams_(watch_streams) {}

  grpc::Status GetJob(grpc::ServerContext* context, const v1::GetJobRequest* request,
                      v1::Job* response) override;
  grpc::Status ListJobs(grpc::ServerContext* context, const v1::ListJobsRequest* request,
                        v1::ListJobsResponse* response) override;
  grpc::Status CancelJob(grpc::ServerContext* context, const v1::CancelJobRequest* request,
                         v1::Job* response) override;
  grpc::Status WatchJob(grpc::ServerContext* context, const v1::WatchJobRequest* request,
                        grpc::ServerWriter<v1::Job>* writer) override;

 private:
  JobQueue* queue_;
  const std::atomic<bool>* stopping_;
  StreamLimiter* watch_streams_;
};

}  // namespace don::server
