#pragma once
// don.v1.JobService: translates requests and delegates to the JobQueue.

#include <atomic>

#include "proto/don/v1/jobs.grpc.pb.h"
#include "server/job_queue.h"

namespace don::server {

/// The API view of a stored job.
v1::Job JobToProto(const JobRecord& job);

class JobServiceImpl final : public v1::JobService::Service {
 public:
  /// `queue` must outlive the service. `stopping` turns true when the server shuts down, so
  /// that WatchJob streams end.
  JobServiceImpl(JobQueue* queue, const std::atomic<bool>* stopping)
      : queue_(queue), stopping_(stopping) {}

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
};

}  // namespace don::server
