#include "server/job_service.h"

#include "absl/strings/str_cat.h"
#include "core/common/status_macros.h"
#include "google/protobuf/util/json_util.h"
#include "server/calibration_runner.h"
#include "server/pagination.h"
#include "server/proto_convert.h"
#include "server/resource_names.h"
#include "server/scene_collector.h"
#include "server/scene_processing.h"
#include "server/status_mapping.h"
#include "server/training_runner.h"

namespace don::server {
namespace {

v1::JobState StateToProto(JobState state) {
  switch (state) {
    case JobState::kQueued:
      return v1::JOB_STATE_QUEUED;
    case JobState::kRunning:
      return v1::JOB_STATE_RUNNING;
    case JobState::kSucceeded:
      return v1::JOB_STATE_SUCCEEDED;
    case JobState::kFailed:
      return v1::JOB_STATE_FAILED;
    case JobState::kCancelled:
      return v1::JOB_STATE_CANCELLED;
    case JobState::kInterrupted:
      return v1::JOB_STATE_INTERRUPTED;
  }
  return v1::JOB_STATE_UNSPECIFIED;
}

}  // namespace

std::optional<JobState> JobStateFromProto(v1::JobState state) {
  switch (state) {
    case v1::JOB_STATE_QUEUED:
      return JobState::kQueued;
    case v1::JOB_STATE_RUNNING:
      return JobState::kRunning;
    case v1::JOB_STATE_SUCCEEDED:
      return JobState::kSucceeded;
    case v1::JOB_STATE_FAILED:
      return JobState::kFailed;
    case v1::JOB_STATE_CANCELLED:
      return JobState::kCancelled;
    case v1::JOB_STATE_INTERRUPTED:
      return JobState::kInterrupted;
    default:
      return std::nullopt;
  }
}

v1::Job JobToProto(const JobRecord& job) {
  v1::Job proto;
  proto.set_name(MakeName("jobs", job.id));
  if (job.type == kCollectScenesJobType) {
    proto.set_type(v1::JOB_TYPE_COLLECT_SCENES);
  } else if (job.type == kTrainModelJobType) {
    proto.set_type(v1::JOB_TYPE_TRAIN_MODEL);
  } else if (job.type == kProcessSceneJobType) {
    proto.set_type(v1::JOB_TYPE_PROCESS_SCENE);
  } else if (job.type == kCalibrateHandEyeJobType) {
    proto.set_type(v1::JOB_TYPE_CALIBRATE_HAND_EYE);
  } else if (job.type == kTrainingRankJobType) {
    proto.set_type(v1::JOB_TYPE_TRAINING_RANK);
  }
  proto.set_state(StateToProto(job.state));
  proto.set_request_id(job.request_id);
  proto.mutable_progress()->set_fraction(job.progress);
  proto.mutable_progress()->set_message(job.progress_message);
  if (job.error_code != 0) {
    proto.mutable_error()->set_code(job.error_code);
    proto.mutable_error()->set_message(job.error_message);
  }
  TimestampFromNs(job.create_time_ns, proto.mutable_create_time());
  if (job.start_time_ns) TimestampFromNs(job.start_time_ns, proto.mutable_start_time());
  if (job.end_time_ns) TimestampFromNs(job.end_time_ns, proto.mutable_end_time());
  if (job.type == kCollectScenesJobType && !job.result.empty()) {
    // Written by the server itself; a parse failure would be a bug, so it is not hidden.
    const auto parsed =
        google::protobuf::util::JsonStringToMessage(job.result, proto.mutable_collect_scenes());
    DON_CHECK(parsed.ok());
  }
  if ((job.type == kTrainModelJobType || job.type == kTrainingRankJobType) && !job.result.empty()) {
    const auto parsed =
        google::protobuf::util::JsonStringToMessage(job.result, proto.mutable_training());
    DON_CHECK(parsed.ok());
  }
  if (job.type == kProcessSceneJobType && !job.result.empty()) {
    const auto parsed =
        google::protobuf::util::JsonStringToMessage(job.result, proto.mutable_process_scene());
    DON_CHECK(parsed.ok());
  }
  if (job.type == kCalibrateHandEyeJobType && !job.result.empty()) {
    const auto parsed =
        google::protobuf::util::JsonStringToMessage(job.result, proto.mutable_calibration());
    DON_CHECK(parsed.ok());
  }
  proto.set_params_json(job.params);
  return proto;
}

grpc::Status JobServiceImpl::GetJob(grpc::ServerContext*, const v1::GetJobRequest* request,
                                    v1::Job* response) {
  absl::StatusOr<std::string> id = ParseName(request->name(), "jobs", "name");
  if (!id.ok()) return ToGrpcStatus(id.status());
  absl::StatusOr<JobRecord> job = queue_->Get(*id);
  if (!job.ok()) return ToGrpcStatus(job.status());
  *response = JobToProto(*job);
  return grpc::Status::OK;
}

grpc::Status JobServiceImpl::ListJobs(grpc::ServerContext*, const v1::ListJobsRequest* request,
                                      v1::ListJobsResponse* response) {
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
  // One more than asked for tells whether another page follows.
  absl::StatusOr<std::vector<JobRecord>> jobs =
      queue_->List(state, page->before_sequence, page->limit + 1);
  if (!jobs.ok()) return ToGrpcStatus(jobs.status());
  const bool more = static_cast<int>(jobs->size()) > page->limit;
  if (more) jobs->resize(page->limit);
  for (const JobRecord& job : *jobs) *response->add_jobs() = JobToProto(job);
  if (more) response->set_next_page_token(NextPageToken(jobs->back().sequence));
  return grpc::Status::OK;
}

grpc::Status JobServiceImpl::CancelJob(grpc::ServerContext*, const v1::CancelJobRequest* request,
                                       v1::Job* response) {
  absl::StatusOr<std::string> id = ParseName(request->name(), "jobs", "name");
  if (!id.ok()) return ToGrpcStatus(id.status());
  absl::StatusOr<JobRecord> job = queue_->Cancel(*id);
  if (!job.ok()) return ToGrpcStatus(job.status());
  *response = JobToProto(*job);
  return grpc::Status::OK;
}

grpc::Status StreamJobUpdates(JobQueue& queue, const std::atomic<bool>& stopping,
                              grpc::ServerContext* context, const std::string& id,
                              grpc::ServerWriter<v1::Job>* writer) {
  std::string last_sent;
  uint64_t seen = 0;
  while (true) {
    seen = queue.version();
    absl::StatusOr<JobRecord> job = queue.Get(id);
    if (!job.ok()) return ToGrpcStatus(job.status());
    const v1::Job proto = JobToProto(*job);
    const std::string serialized = proto.SerializeAsString();
    if (serialized != last_sent) {
      if (!writer->Write(proto)) return grpc::Status(grpc::StatusCode::CANCELLED, "client left");
      last_sent = serialized;
    }
    if (IsTerminal(job->state)) return grpc::Status::OK;
    if (context->IsCancelled()) return grpc::Status(grpc::StatusCode::CANCELLED, "cancelled");
    if (stopping.load()) {
      return grpc::Status(grpc::StatusCode::UNAVAILABLE,
                          "the server is shutting down; watch again after it restarts");
    }
    queue.WaitForChange(seen, 200);
  }
}

grpc::Status JobServiceImpl::WatchJob(grpc::ServerContext* context,
                                      const v1::WatchJobRequest* request,
                                      grpc::ServerWriter<v1::Job>* writer) {
  absl::StatusOr<std::string> id = ParseName(request->name(), "jobs", "name");
  if (!id.ok()) return ToGrpcStatus(id.status());
  absl::StatusOr<StreamLimiter::Slot> slot = watch_streams_->Acquire(context->peer());
  if (!slot.ok()) return ToGrpcStatus(slot.status());
  return StreamJobUpdates(*queue_, *stopping_, context, *id, writer);
}

}  // namespace don::server
