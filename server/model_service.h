#pragma once
// don.v1.ModelService: the trained models (list, get with lineage and metrics, delete).

#include <string>

#include "absl/status/statusor.h"
#include "proto/don/v1/models.grpc.pb.h"
#include "server/job_queue.h"
#include "server/model_registry.h"
#include "server/model_store.h"

namespace don::server {

/// The committed model `id`, which alone may be served. Errors name `field`: NOT_FOUND for an
/// unknown (or deleted, or never finished) model; FAILED_PRECONDITION, naming the job, while
/// its training job is queued or running.
absl::StatusOr<ModelRecord> FindServableModel(ModelStore& models, JobQueue& queue,
                                              const std::string& id, const std::string& field);

/// The one resolution of a model name for every service: any of the four forms of
/// server/model_names.h, to the committed, servable model it names (labels filled in).
/// Errors name `field` and quote `name`: INVALID_ARGUMENT when malformed; NOT_FOUND for an
/// unknown id, name, label or version; FAILED_PRECONDITION while the model's training job has
/// not succeeded (for "models/{name}", only when no version is ready).
absl::StatusOr<ModelRecord> ResolveServableModel(ModelStore& models, JobQueue& queue,
                                                 const std::string& name,
                                                 const std::string& field);

/// The API view of a model; reads descriptor_stats.yaml (metrics) and model.pt's size from
/// `dir`.
v1::Model ModelToProto(const ModelRecord& record, const std::filesystem::path& dir);

class ModelServiceImpl final : public v1::ModelService::Service {
 public:
  /// All pointers must outlive the service.
  ModelServiceImpl(ModelStore* models, JobQueue* queue, ModelRegistry* registry)
      : models_(models), queue_(queue), registry_(registry) {}

  grpc::Status ListModels(grpc::ServerContext*, const v1::ListModelsRequest* request,
                          v1::ListModelsResponse* response) override;
  grpc::Status GetModel(grpc::ServerContext*, const v1::GetModelRequest* request,
                        v1::Model* response) override;
  grpc::Status DeleteModel(grpc::ServerContext*, const v1::DeleteModelRequest* request,
                           v1::DeleteModelResponse* response) override;
  grpc::Status SetModelLabel(grpc::ServerContext*, const v1::SetModelLabelRequest* request,
                             v1::Model* response) override;
  grpc::Status DeleteModelLabel(grpc::ServerContext*, const v1::DeleteModelLabelRequest* request,
                                v1::DeleteModelLabelResponse* response) override;

 private:
  /// ModelToProto plus what the registry knows (ready, loaded).
  absl::StatusOr<v1::Model> ToProto(const ModelRecord& record) const;

  ModelStore* models_;
  JobQueue* queue_;
  ModelRegistry* registry_;
};

}  // namespace don::server
