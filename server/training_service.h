#pragma once
// don.v1.TrainingService: training jobs (submit, get, list, cancel, watch). Translates requests
// and delegates to the JobQueue (type kTrainModelJobType) and the TrainingRunner's checks.

#include <atomic>

#include "core/training/presets.h"
#include "proto/don/v1/training.grpc.pb.h"
#include "server/job_queue.h"
#include "server/stream_limiter.h"
#include "server/training_runner.h"

namespace don::server {

/// The API view of a preset of core's table: its description and the settings
/// ApplyTrainingPreset chooses.
absl::StatusOr<v1::TrainingPreset> TrainingPresetToProto(const training::TrainingPresetInfo& info);

class TrainingServiceImpl final : public v1::TrainingService::Service {
 public:
  /// All pointers must outlive the service; `stopping` turns true when the server shuts down.
  /// `watch_streams` caps WatchTraining streams (shared with JobService.WatchJob).
  TrainingServiceImpl(JobQueue* queue, const TrainingRunner* runner,
                      const std::atomic<bool>* stopping, StreamLimiter* watch_streams)
      : queue_(queue), runner_(runner), stopping_(stopping), watch_streams_(watch_streams) {}

  grpc::Status SubmitTraining(grpc::ServerContext*, const v1::SubmitTrainingRequest* request,
                              v1::Job* response) override;
  grpc::Status GetTraining(grpc::ServerContext*, const v1::GetTrainingRequest* request,
                           v1::Job* response) override;
  grpc::Status ListTrainings(grpc::ServerContext*, const v1::ListTrainingsRequest* request,
                             v1::ListTrainingsResponse* response) override;
  grpc::Status CancelTraining(grpc::ServerContext*, const v1::CancelTrainingRequest* request,
                              v1::Job* response) override;
  grpc::Status WatchTraining(grpc::ServerContext* context, const v1::WatchTrainingRequest* request,
                             grpc::ServerWriter<v1::Job>* writer) override;
  grpc::Status ListTrainingPresets(grpc::ServerContext*, const v1::ListTrainingPresetsRequest*,
                                   v1::ListTrainingPresetsResponse* response) override;

 private:
  /// The id of training job `name`: INVALID_ARGUMENT for a malformed name, NOT_FOUND for an
  /// unknown job or one of another type.
  absl::StatusOr<std::string> TrainingJobId(const std::string& name) const;

  JobQueue* queue_;
  const TrainingRunner* runner_;
  const std::atomic<bool>* stopping_;
  StreamLimiter* watch_streams_;
};

}  // namespace don::server
