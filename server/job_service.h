#pragma once
// don.v1.JobService: translates requests and delegates to the JobQueue.

#include <atomic>
#include <map>
#include <mutex>
#include <optional>
#include <string>

#include "absl/status/statusor.h"
#include "proto/don/v1/jobs.grpc.pb.h"
#include "server/job_queue.h"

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

/// Caps the streams one client holds open at once (each holds a server thread). A client is
/// its host as gRPC reports the peer ("ipv4:10.0.0.7", without the port), so opening more
/// connections does not raise the cap; clients behind one NAT share it. Thread-safe.
class StreamLimiter {
 public:
  /// `max_per_client` >= 1.
  explicit StreamLimiter(int max_per_client) : max_per_client_(max_per_client) {}

  /// Holds one stream's place until destroyed.
  class Slot {
   public:
    Slot(Slot&& other) noexcept : limiter_(other.limiter_), client_(std::move(other.client_)) {
      other.limiter_ = nullptr;
    }
    Slot& operator=(Slot&&) = delete;
    ~Slot() {
      if (limiter_ != nullptr) limiter_->Release(client_);
    }

   private:
    friend class StreamLimiter;
    Slot(StreamLimiter* limiter, std::string client)
        : limiter_(limiter), client_(std::move(client)) {}
    StreamLimiter* limiter_;
    std::string client_;
  };

  /// A place for a stream of `peer` (grpc::ServerContext::peer()), or RESOURCE_EXHAUSTED
  /// saying the cap, when that client already holds `max_per_client` streams.
  absl::StatusOr<Slot> Acquire(const std::string& peer);
  /// "ipv4:127.0.0.1:5555" -> "ipv4:127.0.0.1", "ipv6:[::1]:5555" -> "ipv6:[::1]"; other forms
  /// (unix sockets) as they are.
  static std::string ClientOf(const std::string& peer);

 private:
  void Release(const std::string& client);
  const int max_per_client_;
  std::mutex mutex_;
  std::map<std::string, int> open_;  // client -> open streams (> 0)
};

class JobServiceImpl final : public v1::JobService::Service {
 public:
  /// `queue` must outlive the service. `stopping` turns true when the server shuts down, so
  /// that WatchJob streams end. `max_watch_streams_per_client`: see StreamLimiter.
  JobServiceImpl(JobQueue* queue, const std::atomic<bool>* stopping,
                 int max_watch_streams_per_client = 16)
      : queue_(queue), stopping_(stopping), watch_streams_(max_watch_streams_per_client) {}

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
  StreamLimiter watch_streams_;
};

}  // namespace don::server
