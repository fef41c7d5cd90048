#include "server/model_service.h"

#include "absl/strings/str_cat.h"
#include "google/protobuf/util/json_util.h"
#include "core/common/status_macros.h"
#include "core/model/model_folder.h"
#include "server/pagination.h"
#include "server/proto_convert.h"
#include "server/log.h"
#include "server/model_names.h"
#include "server/resource_names.h"
#include "server/status_mapping.h"
#include "proto/don/v1/training.pb.h"
#include "server/training_runner.h"

namespace don::server {
namespace fs = std::filesystem;
namespace {

absl::Status WithField(const absl::Status& status, const std::string& field) {
  if (status.ok()) return status;
  return absl::Status(status.code(), absl::StrCat(field, ": ", status.message()));
}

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

// The oldest training job, queued or running, whose model will register as `model_name`
// (nullopt: none).
absl::StatusOr<std::optional<JobRecord>> PendingTrainingOf(JobQueue& queue,
                                                           const std::string& model_name) {
  std::optional<JobRecord> oldest;
  for (const JobState state : {JobState::kRunning, JobState::kQueued}) {
    DON_ASSIGN_OR_RETURN(const std::vector<JobRecord> jobs,
                         queue.List(state, 0, 1000, kTrainModelJobType));
    for (const JobRecord& job : jobs) {  // newest first
      v1::SubmitTrainingRequest request;
      if (!google::protobuf::util::JsonStringToMessage(job.params, &request).ok() ||
          request.model_name() != model_name) {
        continue;
      }
      if (!oldest || job.sequence < oldest->sequence) oldest = job;
    }
  }
  return oldest;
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

absl::StatusOr<ModelRecord> ResolveServableModel(ModelStore& models, JobQueue& queue,
                                                 const std::string& name,
                                                 const std::string& field) {
  DON_ASSIGN_OR_RETURN(const ModelReference reference, ParseModelReference(name, field));
  const std::string& model_name = reference.kind == ModelReference::Kind::kIdOrName
                                      ? reference.id_or_name
                                      : reference.model_name;
  // An id (of a model or of a training job that will write one) comes first; names never
  // have the form of a generated id.
  if (reference.kind == ModelReference::Kind::kIdOrName) {
    absl::StatusOr<ModelRecord> by_id = models.Get(model_name);
    if (!by_id.ok() && !absl::IsNotFound(by_id.status())) return by_id.status();
    if (by_id.ok() || queue.Get(model_name).ok() ||
        !ValidateModelName(model_name, field).ok()) {
      return FindServableModel(models, queue, model_name, field);
    }
  }
  DON_ASSIGN_OR_RETURN(const bool known, models.HasModelName(model_name));
  if (!known) {
    // A name whose first version is still training is not ready rather than unknown.
    DON_ASSIGN_OR_RETURN(const std::optional<JobRecord> pending,
                         PendingTrainingOf(queue, model_name));
    if (pending) {
      return absl::FailedPreconditionError(absl::StrCat(
          field, ": model ", name, " is not ready: its first version is being trained by jobs/",
          pending->id, ", which is ", JobStateName(pending->state),
          pending->progress_message.empty() ? ""
                                            : absl::StrCat(" (", pending->progress_message, ")")));
    }
    return absl::NotFoundError(absl::StrCat(
        field, ": model ", name, " not found (no model has the ",
        reference.kind == ModelReference::Kind::kIdOrName ? "id or name " : "name ", model_name,
        ")"));
  }
  auto not_found = [&](const absl::Status& status) {
    return absl::Status(status.code(), absl::StrCat(field, ": ", name, ": ", status.message()));
  };
  switch (reference.kind) {
    case ModelReference::Kind::kIdOrName: {
      DON_ASSIGN_OR_RETURN(const std::vector<ModelRecord> versions,
                           models.ListVersions(model_name));
      absl::Status first_error =
          absl::NotFoundError(absl::StrCat(field, ": ", name, ": every version of ", model_name,
                                           " was deleted"));
      for (const ModelRecord& version : versions) {  // newest first
        absl::StatusOr<ModelRecord> servable = FindServableModel(models, queue, version.id, field);
        if (servable.ok()) return servable;
        if (&version == &versions.front()) first_error = servable.status();
      }
      return first_error;
    }
    case ModelReference::Kind::kLabel: {
      absl::StatusOr<ModelRecord> record = models.GetLabelled(model_name, reference.label);
      if (!record.ok()) return not_found(record.status());
      return FindServableModel(models, queue, record->id, field);
    }
    case ModelReference::Kind::kVersion: {
      absl::StatusOr<ModelRecord> record = models.GetVersion(model_name, reference.version);
      if (!record.ok()) return not_found(record.status());
      return FindServableModel(models, queue, record->id, field);
    }
  }
  return absl::InternalError("unknown model reference kind");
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
  model.set_model_name(record.model_name);
  model.set_version(record.version);
  for (const std::string& label : record.labels) model.add_labels(label);
  return model;
}

absl::StatusOr<v1::Model> ModelServiceImpl::ToProto(const ModelRecord& record) const {
  DON_ASSIGN_OR_RETURN(const fs::path dir, models_->ModelDir(record.id));
  v1::Model model = ModelToProto(record, dir);
  // Callers pass servable records: ready unless the folder or the last load is broken.
  model.set_ready(model::ReadModelFolder(dir).ok() && !registry_->LoadFailure(record.id));
  model.set_loaded(registry_->IsResident(record.id));
  return model;
}

grpc::Status ModelServiceImpl::ListModels(grpc::ServerContext*,
                                          const v1::ListModelsRequest* request,
                                          v1::ListModelsResponse* response) {
  absl::StatusOr<PageRequest> page = ParsePageRequest(request->page_size(), request->page_token());
  if (!page.ok()) return ToGrpcStatus(page.status());
  absl::StatusOr<std::vector<ModelRecord>> models;
  if (request->model_name().empty()) {
    models = models_->List(page->before_sequence, page->limit + 1);
  } else {
    if (absl::Status valid = ValidateModelName(request->model_name(), "model_name"); !valid.ok()) {
      return ToGrpcStatus(valid);
    }
    models = models_->ListVersions(request->model_name());  // newest first, as sequence
    if (models.ok()) {
      std::vector<ModelRecord> page_of;
      for (ModelRecord& record : *models) {
        if (page->before_sequence != 0 && record.sequence >= page->before_sequence) continue;
        if (static_cast<int>(page_of.size()) > page->limit) break;
        page_of.push_back(std::move(record));
      }
      *models = std::move(page_of);
    }
  }
  if (!models.ok()) return ToGrpcStatus(models.status());
  const bool more = static_cast<int>(models->size()) > page->limit;
  if (more) models->resize(page->limit);
  for (const ModelRecord& record : *models) {
    if (!FindServableModel(*models_, *queue_, record.id, "name").ok()) continue;  // not ready
    absl::StatusOr<v1::Model> model = ToProto(record);
    if (!model.ok()) return ToGrpcStatus(model.status());
    *response->add_models() = *std::move(model);
  }
  if (more) response->set_next_page_token(NextPageToken(models->back().sequence));
  return grpc::Status::OK;
}

grpc::Status ModelServiceImpl::GetModel(grpc::ServerContext*, const v1::GetModelRequest* request,
                                        v1::Model* response) {
  absl::StatusOr<ModelRecord> record =
      ResolveServableModel(*models_, *queue_, request->name(), "name");
  if (!record.ok()) return ToGrpcStatus(record.status());
  absl::StatusOr<v1::Model> model = ToProto(*record);
  if (!model.ok()) return ToGrpcStatus(model.status());
  *response = *std::move(model);
  return grpc::Status::OK;
}

grpc::Status ModelServiceImpl::DeleteModel(grpc::ServerContext*,
                                           const v1::DeleteModelRequest* request,
                                           v1::DeleteModelResponse*) {
  absl::StatusOr<ModelRecord> record =
      ResolveServableModel(*models_, *queue_, request->name(), "name");
  if (!record.ok()) return ToGrpcStatus(record.status());
  if (absl::Status deleted = models_->Delete(record->id); !deleted.ok()) {
    return ToGrpcStatus(WithField(deleted, "name"));
  }
  registry_->Evict(record->id);
  return grpc::Status::OK;
}

grpc::Status ModelServiceImpl::SetModelLabel(grpc::ServerContext*,
                                             const v1::SetModelLabelRequest* request,
                                             v1::Model* response) {
  const std::string& model_name = request->model_name();
  if (absl::Status valid = ValidateModelName(model_name, "model_name"); !valid.ok()) {
    return ToGrpcStatus(valid);
  }
  if (absl::Status valid = ValidateModelLabel(request->label(), "label"); !valid.ok()) {
    return ToGrpcStatus(valid);
  }
  if (request->version() < 1) {
    return ToGrpcStatus(absl::InvalidArgumentError(absl::StrCat(
        "version: ", request->version(), " is not a version (versions start at 1)")));
  }
  absl::StatusOr<bool> known = models_->HasModelName(model_name);
  if (!known.ok()) return ToGrpcStatus(known.status());
  if (!*known) {
    return ToGrpcStatus(absl::NotFoundError(
        absl::StrCat("model_name: no model is named ", model_name)));
  }
  absl::StatusOr<ModelRecord> record = models_->GetVersion(model_name, request->version());
  if (!record.ok()) return ToGrpcStatus(WithField(record.status(), "version"));
  if (absl::Status servable = FindServableModel(*models_, *queue_, record->id, "version").status();
      !servable.ok()) {
    return ToGrpcStatus(servable);
  }
  // SetLabel checks the version again under the database lock, so a concurrent DeleteModel
  // either sees the label (and refuses) or deletes the version first (and this fails).
  if (request->has_expected_version() && request->expected_version() < 0) {
    return ToGrpcStatus(absl::InvalidArgumentError(
        absl::StrCat("expected_version: ", request->expected_version(),
                     " is not a version (0: the label must not exist yet; versions start at 1)")));
  }
  std::optional<int64_t> expected;
  if (request->has_expected_version()) expected = request->expected_version();
  if (absl::Status set =
          models_->SetLabel(model_name, request->label(), request->version(), expected);
      !set.ok()) {
    return ToGrpcStatus(WithField(set, absl::IsAborted(set) ? "expected_version" : "version"));
  }
  LogEvent("model_label_set", {{"model_name", model_name},
                               {"label", request->label()},
                               {"version", absl::StrCat(request->version())},
                               {"model", MakeName("models", record->id)}});
  record = models_->Get(record->id);
  if (!record.ok()) return ToGrpcStatus(record.status());
  absl::StatusOr<v1::Model> model = ToProto(*record);
  if (!model.ok()) return ToGrpcStatus(model.status());
  *response = *std::move(model);
  return grpc::Status::OK;
}

grpc::Status ModelServiceImpl::DeleteModelLabel(grpc::ServerContext*,
                                                const v1::DeleteModelLabelRequest* request,
                                                v1::DeleteModelLabelResponse*) {
  if (absl::Status valid = ValidateModelName(request->model_name(), "model_name"); !valid.ok()) {
    return ToGrpcStatus(valid);
  }
  if (absl::Status valid = ValidateModelLabel(request->label(), "label"); !valid.ok()) {
    return ToGrpcStatus(valid);
  }
  absl::Status removed = models_->RemoveLabel(request->model_name(), request->label());
  if (!removed.ok()) return ToGrpcStatus(WithField(removed, "label"));
  LogEvent("model_label_deleted",
           {{"model_name", request->model_name()}, {"label", request->label()}});
  return grpc::Status::OK;
}

}  // namespace don::server
