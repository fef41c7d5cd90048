#include "server/model_service.h"

#include "absl/strings/str_cat.h"
#include "core/common/status_macros.h"
#include "core/model/model_folder.h"
#include "server/pagination.h"
#include "server/proto_convert.h"
#include "server/resource_names.h"
#include "server/status_mapping.h"
#include "server/training_runner.h"

namespace don::server {
namespace fs = std::filesystem;
namespace {

// Metrics from descriptor_stats.yaml (model::ReadDescriptorStatistics, the one reader of what
// training::Train writes); false if absent or unreadable.
bool ReadMetrics(const fs::path& path, v1::ModelMetrics* metrics) {
  const absl::StatusOr<model::DescriptorStatistics> stats = model::ReadDescriptorStatistics(path);
  if (!stats.ok()) return false;
  metrics->set_match_distance_p50(stats->match_distance_p50);
  metrics->set_match_distance_p95(stats->match_distance_p95);
  metrics->set_nonmatch_distance_p05(stats->nonmatch_distance_p05);
  metrics->set_nonmatch_distance_p50(stats->nonmatch_distance_p50);
  metrics->set_match_threshold(stats->match_threshold);
  metrics->set_samples(stats->samples);
  return true;
}

}  // namespace

absl::StatusOr<ModelRecord> FindServableModel(ModelStore& models, JobQueue& queue,
                                              const std::string& id, const std::string& field) {
  absl::StatusOr<ModelRecord> record = models.Get(id);
  if (!record.ok() && !absl::IsNotFound(record.status())) return record.status();
  // The model's training job, if any: the model is served only once that job SUCCEEDED (it is
  // committed a moment before the job records its success).
  absl::StatusOr<JobRecord> job =
      queue.Get(record.ok() && !record->job_id.empty() ? record->job_id : id);
  if (record.ok()) {
    if (job.ok() && job->type == kTrainModelJobType && job->state != JobState::kSucceeded) {
      return absl::FailedPreconditionError(absl::StrCat(field, ": models/", id,
                                                        " is not ready: its training job jobs/",
                                                        job->id, " is ", JobStateName(job->state)));
    }
    return record;
  }
  if (job.ok() && job->type == kTrainModelJobType) {
    if (!IsTerminal(job->state)) {
      return absl::FailedPreconditionError(absl::StrCat(
          field, ": models/", id, " is not ready: its training job jobs/", id, " is ",
          JobStateName(job->state),
          job->progress_message.empty() ? "" : absl::StrCat(" (", job->progress_message, ")")));
    }
    if (job->state != JobState::kSucceeded) {
      return absl::NotFoundError(absl::StrCat(field, ": model models/", id,
                                              " not found: its training job jobs/", id, " ended ",
                                              JobStateName(job->state)));
    }
  }
  return absl::NotFoundError(absl::StrCat(field, ": model models/", id, " not found"));
}

v1::Model ModelToProto(const ModelRecord& record, const fs::path& dir) {
  v1::Model model;
  model.set_name(MakeName("models", record.id));
  if (!record.job_id.empty()) model.set_job(MakeName("jobs", record.job_id));
  for (const std::string& scene : record.scenes) model.add_scenes(MakeName("scenes", scene));
  model.set_preset(record.preset);
  model.set_steps(record.steps);
  model.set_final_loss(record.final_loss);
  TimestampFromNs(record.create_time_ns, model.mutable_create_time());
  model.set_backbone(record.backbone);
  model.set_descriptor_dim(record.descriptor_dim);
  model.set_normalize_descriptors(record.normalize_descriptors);
  model.set_image_width(record.image_width);
  model.set_image_height(record.image_height);
  v1::ModelMetrics metrics;
  if (ReadMetrics(dir / model::kDescriptorStatsFileName, &metrics))
    *model.mutable_metrics() = metrics;
  std::error_code error;
  const auto bytes = fs::file_size(dir / model::kWeightsFileName, error);
  if (!error) model.set_size_bytes(static_cast<int64_t>(bytes));
  return model;
}

grpc::Status ModelServiceImpl::ListModels(grpc::ServerContext*,
                                          const v1::ListModelsRequest* request,
                                          v1::ListModelsResponse* response) {
  absl::StatusOr<PageRequest> page = ParsePageRequest(request->page_size(), request->page_token());
  if (!page.ok()) return ToGrpcStatus(page.status());
  absl::StatusOr<std::vector<ModelRecord>> models =
      models_->List(page->before_sequence, page->limit + 1);
  if (!models.ok()) return ToGrpcStatus(models.status());
  const bool more = static_cast<int>(models->size()) > page->limit;
  if (more) models->resize(page->limit);
  for (const ModelRecord& record : *models) {
    if (!FindServableModel(*models_, *queue_, record.id, "name").ok()) continue;  // not ready
    absl::StatusOr<fs::path> dir = models_->ModelDir(record.id);
    if (!dir.ok()) return ToGrpcStatus(dir.status());
    *response->add_models() = ModelToProto(record, *dir);
  }
  if (more) response->set_next_page_token(NextPageToken(models->back().sequence));
  return grpc::Status::OK;
}

grpc::Status ModelServiceImpl::GetModel(grpc::ServerContext*, const v1::GetModelRequest* request,
                                        v1::Model* response) {
  absl::StatusOr<std::string> id = ParseName(request->name(), "models", "name");
  if (!id.ok()) return ToGrpcStatus(id.status());
  absl::StatusOr<ModelRecord> record = FindServableModel(*models_, *queue_, *id, "name");
  if (!record.ok()) return ToGrpcStatus(record.status());
  absl::StatusOr<fs::path> dir = models_->ModelDir(*id);
  if (!dir.ok()) return ToGrpcStatus(dir.status());
  *response = ModelToProto(*record, *dir);
  return grpc::Status::OK;
}

grpc::Status ModelServiceImpl::DeleteModel(grpc::ServerContext*,
                                           const v1::DeleteModelRequest* request,
                                           v1::DeleteModelResponse*) {
  absl::StatusOr<std::string> id = ParseName(request->name(), "models", "name");
  if (!id.ok()) return ToGrpcStatus(id.status());
  absl::StatusOr<ModelRecord> record = FindServableModel(*models_, *queue_, *id, "name");
  if (!record.ok()) return ToGrpcStatus(record.status());
  if (absl::Status deleted = models_->Delete(*id); !deleted.ok()) return ToGrpcStatus(deleted);
  registry_->Evict(*id);
  return grpc::Status::OK;
}

}  // namespace don::server
