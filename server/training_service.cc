#include "server/training_service.h"

#include "absl/strings/str_cat.h"
#include "core/common/status_macros.h"
#include "core/training/presets.h"
#include "google/protobuf/util/json_util.h"
#include "server/job_service.h"
#include "server/pagination.h"
#include "server/resource_names.h"
#include "server/status_mapping.h"

namespace don::server {

absl::StatusOr<v1::TrainingPreset> TrainingPresetToProto(
    const training::TrainingPresetInfo& info) {
  training::TrainerOptions o;
  DON_RETURN_IF_ERROR(training::ApplyTrainingPreset(info.name, &o));
  v1::TrainingPreset preset;
  preset.set_name(info.name);
  preset.set_description(info.description);
  preset.set_backbone(model::BackboneName(o.model.backbone));
  preset.set_decoder(model::DecoderName(o.model.decoder));
  preset.set_descriptor_dim(o.model.descriptor_dim);
  preset.set_normalize_descriptors(o.model.normalize_descriptors);
  preset.set_image_width(o.dataset.image_width);
  preset.set_image_height(o.dataset.image_height);
  preset.set_loss(o.loss.type);
  preset.set_steps(o.steps);
  preset.set_pairs_per_step(o.pairs_per_step);
  preset.set_learning_rate(o.learning_rate);
  preset.set_cross_object_probability(o.cross_object_probability);
  preset.set_synthetic_multi_object_probability(o.synthetic_multi_object_probability);
  preset.set_cross_instance_probability(o.cross_instance_probability);
  preset.set_needs_scene_labels(info.needs_scene_labels);
  preset.set_crop_width(o.crop_width);
  preset.set_crop_height(o.crop_height);
  preset.set_upsampling(model::UpsamplingName(o.model.upsampling));
  return preset;
}

grpc::Status TrainingServiceImpl::ListTrainingPresets(grpc::ServerContext*,
                                                      const v1::ListTrainingPresetsRequest*,
                                                      v1::ListTrainingPresetsResponse* response) {
  for (const training::TrainingPresetInfo& info : training::TrainingPresets()) {
    absl::StatusOr<v1::TrainingPreset> preset = TrainingPresetToProto(info);
    if (!preset.ok()) return ToGrpcStatus(preset.status());
    *response->add_presets() = std::move(*preset);
  }
  response->set_default_preset(training::kDefaultTrainingPreset);
  return grpc::Status::OK;
}

absl::StatusOr<std::string> TrainingServiceImpl::TrainingJobId(const std::string& name) const {
  DON_ASSIGN_OR_RETURN(std::string id, ParseName(name, "jobs", "name"));
  DON_ASSIGN_OR_RETURN(JobRecord job, queue_->Get(id));
  if (job.type != kTrainModelJobType) {
    return absl::NotFoundError(
        absl::StrCat("name: ", name, " is a ", job.type, " job, not a training job"));
  }
  return id;
}

grpc::Status TrainingServiceImpl::SubmitTraining(grpc::ServerContext*,
                                                 const v1::SubmitTrainingRequest* request,
                                                 v1::Job* response) {
  // initial_model names an id from here on (a label that moves later does not change the job).
  absl::StatusOr<v1::SubmitTrainingRequest> resolved =
      runner_->ResolveInitialModel(*request, *queue_);
  if (!resolved.ok()) return ToGrpcStatus(resolved.status());
  if (absl::Status valid = runner_->Validate(*resolved); !valid.ok()) return ToGrpcStatus(valid);
  // The params identify the request for idempotency: everything but the request_id.
  v1::SubmitTrainingRequest params = *std::move(resolved);
  params.clear_request_id();
  std::string params_json;
  if (!google::protobuf::util::MessageToJsonString(params, &params_json).ok()) {
    return ToGrpcStatus(absl::InternalError("cannot serialise the request"));
  }
  absl::StatusOr<JobRecord> job =
      queue_->Submit(kTrainModelJobType, request->request_id(), params_json);
  if (!job.ok()) return ToGrpcStatus(job.status());
  *response = JobToProto(*job);
  return grpc::Status::OK;
}

grpc::Status TrainingServiceImpl::GetTraining(grpc::ServerContext*,
                                              const v1::GetTrainingRequest* request,
                                              v1::Job* response) {
  absl::StatusOr<std::string> id = TrainingJobId(request->name());
  if (!id.ok()) return ToGrpcStatus(id.status());
  absl::StatusOr<JobRecord> job = queue_->Get(*id);
  if (!job.ok()) return ToGrpcStatus(job.status());
  *response = JobToProto(*job);
  return grpc::Status::OK;
}

grpc::Status TrainingServiceImpl::ListTrainings(grpc::ServerContext*,
                                                const v1::ListTrainingsRequest* request,
                                                v1::ListTrainingsResponse* response) {
  absl::StatusOr<PageRequest> page = ParsePageRequest(request->page_size(), request->page_token());
  if (!page.ok()) return ToGrpcStatus(page.status());
  std::optional<JobState> state;
  if (request->state() != v1::JOB_STATE_UNSPECIFIED) {
    state = JobStateFromProto(request->state());
    if (!state) {
      return ToGrpcStatus(
          absl::InvalidArgumentError(absl::StrCat("state: unknown job state ", request->state())));
    }
  }
  absl::StatusOr<std::vector<JobRecord>> jobs =
      queue_->List(state, page->before_sequence, page->limit + 1, kTrainModelJobType);
  if (!jobs.ok()) return ToGrpcStatus(jobs.status());
  const bool more = static_cast<int>(jobs->size()) > page->limit;
  if (more) jobs->resize(page->limit);
  for (const JobRecord& job : *jobs) *response->add_trainings() = JobToProto(job);
  if (more) response->set_next_page_token(NextPageToken(jobs->back().sequence));
  return grpc::Status::OK;
}

grpc::Status TrainingServiceImpl::CancelTraining(grpc::ServerContext*,
                                                 const v1::CancelTrainingRequest* request,
                                                 v1::Job* response) {
  absl::StatusOr<std::string> id = TrainingJobId(request->name());
  if (!id.ok()) return ToGrpcStatus(id.status());
  absl::StatusOr<JobRecord> job = queue_->Cancel(*id);
  if (!job.ok()) return ToGrpcStatus(job.status());
  *response = JobToProto(*job);
  return grpc::Status::OK;
}

grpc::Status TrainingServiceImpl::WatchTraining(grpc::ServerContext* context,
                                                const v1::WatchTrainingRequest* request,
                                                grpc::ServerWriter<v1::Job>* writer) {
  // The cap before the job store is read: a client over it costs the server nothing more.
  if (absl::Status named = ParseName(request->name(), "jobs", "name").status(); !named.ok()) {
    return ToGrpcStatus(named);
  }
  absl::StatusOr<StreamLimiter::Slot> slot = watch_streams_->Acquire(context->peer());
  if (!slot.ok()) return ToGrpcStatus(slot.status());
  absl::StatusOr<std::string> id = TrainingJobId(request->name());
  if (!id.ok()) return ToGrpcStatus(id.status());
  return StreamJobUpdates(*queue_, *stopping_, context, *id, writer);
}

}  // namespace don::server
