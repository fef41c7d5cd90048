#include "server/scene_service.h"

#include <algorithm>
#include <filesystem>

#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"
#include "core/common/status_macros.h"
#include "core/scene/scene_log.h"
#include "google/protobuf/util/json_util.h"
#include "server/job_service.h"
#include "server/pagination.h"
#include "server/proto_convert.h"
#include "server/resource_names.h"
#include "server/scene_import.h"
#include "server/scene_processing.h"
#include "server/status_mapping.h"

namespace don::server {

grpc::Status SceneServiceImpl::CollectScenes(grpc::ServerContext*,
                                             const v1::CollectScenesRequest* request,
                                             v1::Job* response) {
  if (collector_ == nullptr) {
    return ToGrpcStatus(absl::FailedPreconditionError(
        "this server's robot backend cannot collect scenes (needs --robot=sim)"));
  }
  absl::Status valid = collector_->Validate(*request);
  if (!valid.ok()) return ToGrpcStatus(valid);
  // The params identify the request for idempotency: everything but the request_id.
  v1::CollectScenesRequest params = *request;
  params.clear_request_id();
  std::string params_json;
  if (!google::protobuf::util::MessageToJsonString(params, &params_json).ok()) {
    return ToGrpcStatus(absl::InternalError("cannot serialise the request"));
  }
  absl::StatusOr<JobRecord> job =
      queue_->Submit(kCollectScenesJobType, request->request_id(), params_json);
  if (!job.ok()) return ToGrpcStatus(job.status());
  *response = JobToProto(*job);
  return grpc::Status::OK;
}

absl::Status SceneServiceImpl::Import(grpc::ServerContext* context,
                                      grpc::ServerReader<v1::ImportSceneRequest>* reader,
                                      v1::Scene* response) {
  v1::ImportSceneRequest message;
  if (!reader->Read(&message)) {
    return absl::InvalidArgumentError("header: the stream is empty; send the header first");
  }
  if (message.part_case() != v1::ImportSceneRequest::kHeader) {
    return absl::InvalidArgumentError(
        "header: the stream's first message must be the header (request_id, camera)");
  }
  const std::string request_id = message.header().request_id();
  // A retry of an import that succeeded: the scene is there; the frames sent again are ignored.
  if (absl::StatusOr<SceneRecord> earlier = scenes_->FindByRequestId(request_id); earlier.ok()) {
    while (reader->Read(&message)) {
    }
    return FillScene(*earlier, /*read_log=*/true, response);
  }
  DON_ASSIGN_OR_RETURN(std::unique_ptr<SceneImport> import,
                       SceneImport::Begin(scenes_, message.header()));
  while (reader->Read(&message)) {
    if (context->IsCancelled()) return absl::CancelledError("the client cancelled the import");
    if (message.part_case() != v1::ImportSceneRequest::kFrame) {
      return absl::InvalidArgumentError(absl::StrFormat(
          "frames[%d]: a second header; after the header every message must be a frame",
          import->frames()));
    }
    DON_RETURN_IF_ERROR(import->AddFrame(message.frame()));
  }
  if (context->IsCancelled()) return absl::CancelledError("the client cancelled the import");
  // Two concurrent uploads with one request_id: the first to finish wins.
  if (absl::StatusOr<SceneRecord> earlier = scenes_->FindByRequestId(request_id); earlier.ok()) {
    return FillScene(*earlier, /*read_log=*/true, response);
  }
  DON_ASSIGN_OR_RETURN(const SceneRecord record, import->Finish());
  return FillScene(record, /*read_log=*/true, response);
}

grpc::Status SceneServiceImpl::ImportScene(grpc::ServerContext* context,
                                           grpc::ServerReader<v1::ImportSceneRequest>* reader,
                                           v1::Scene* response) {
  return ToGrpcStatus(Import(context, reader, response));
}

grpc::Status SceneServiceImpl::ProcessScene(grpc::ServerContext*,
                                            const v1::ProcessSceneRequest* request,
                                            v1::Job* response) {
  absl::Status valid = ValidateProcessSceneRequest(*request, *scenes_);
  if (!valid.ok()) return ToGrpcStatus(valid);
  v1::ProcessSceneRequest params = *request;
  params.clear_request_id();
  std::string params_json;
  if (!google::protobuf::util::MessageToJsonString(params, &params_json).ok()) {
    return ToGrpcStatus(absl::InternalError("cannot serialise the request"));
  }
  absl::StatusOr<JobRecord> job =
      queue_->Submit(kProcessSceneJobType, request->request_id(), params_json);
  if (!job.ok()) return ToGrpcStatus(job.status());
  *response = JobToProto(*job);
  return grpc::Status::OK;
}

absl::Status SceneServiceImpl::FillScene(const SceneRecord& record, bool read_log,
                                         v1::Scene* scene) const {
  scene->set_name(MakeName("scenes", record.id));
  scene->set_frame_count(record.frame_count);
  for (const std::string& object : record.objects) scene->add_objects(object);
  if (!record.job_id.empty()) scene->set_job(MakeName("jobs", record.job_id));
  TimestampFromNs(record.create_time_ns, scene->mutable_create_time());
  if (!read_log) return absl::OkStatus();
  DON_ASSIGN_OR_RETURN(const std::filesystem::path dir, scenes_->SceneDir(record.id));
  DON_ASSIGN_OR_RETURN(scene::SceneLog log, scene::SceneLog::Open(dir));
  CameraToProto(log.camera(), scene->mutable_camera());
  scene->set_frame_count(static_cast<int>(log.frames().size()));
  bool masks = !log.frames().empty();
  for (int index : log.FrameIndices()) masks = masks && log.HasMask(index);
  scene->set_has_masks(masks);
  std::error_code error;
  scene->set_has_reconstruction(std::filesystem::exists(log.mesh_path(), error));
  return absl::OkStatus();
}

grpc::Status SceneServiceImpl::ListScenes(grpc::ServerContext*,
                                          const v1::ListScenesRequest* request,
                                          v1::ListScenesResponse* response) {
  absl::StatusOr<PageRequest> page = ParsePageRequest(request->page_size(), request->page_token());
  if (!page.ok()) return ToGrpcStatus(page.status());
  absl::StatusOr<std::vector<SceneRecord>> scenes =
      scenes_->List(page->before_sequence, page->limit + 1);
  if (!scenes.ok()) return ToGrpcStatus(scenes.status());
  const bool more = static_cast<int>(scenes->size()) > page->limit;
  if (more) scenes->resize(page->limit);
  for (const SceneRecord& record : *scenes) {
    absl::Status filled = FillScene(record, /*read_log=*/false, response->add_scenes());
    if (!filled.ok()) return ToGrpcStatus(filled);
  }
  if (more) response->set_next_page_token(NextPageToken(scenes->back().sequence));
  return grpc::Status::OK;
}

grpc::Status SceneServiceImpl::GetScene(grpc::ServerContext*, const v1::GetSceneRequest* request,
                                        v1::Scene* response) {
  absl::StatusOr<std::string> id = ParseName(request->name(), "scenes", "name");
  if (!id.ok()) return ToGrpcStatus(id.status());
  absl::StatusOr<SceneRecord> record = scenes_->Get(*id);
  if (!record.ok()) return ToGrpcStatus(record.status());
  return ToGrpcStatus(FillScene(*record, /*read_log=*/true, response));
}

grpc::Status SceneServiceImpl::ListSceneFrames(grpc::ServerContext*,
                                               const v1::ListSceneFramesRequest* request,
                                               v1::ListSceneFramesResponse* response) {
  return ToGrpcStatus(ListFrames(*request, response));
}

absl::Status SceneServiceImpl::ListFrames(const v1::ListSceneFramesRequest& request,
                                          v1::ListSceneFramesResponse* response) const {
  DON_ASSIGN_OR_RETURN(const std::string id, ParseName(request.scene(), "scenes", "scene"));
  absl::StatusOr<SceneRecord> record = scenes_->Get(id);
  if (!record.ok()) {
    return absl::Status(record.status().code(),
                        absl::StrCat("scene: ", record.status().message()));
  }
  DON_ASSIGN_OR_RETURN(const std::filesystem::path dir, scenes_->SceneDir(id));
  DON_ASSIGN_OR_RETURN(const scene::SceneLog log, scene::SceneLog::Open(dir));
  std::vector<scene::FrameRecord> frames = log.frames();
  std::sort(frames.begin(), frames.end(),
            [](const auto& a, const auto& b) { return a.index < b.index; });
  response->set_scene(MakeName("scenes", id));
  std::error_code error;
  for (const scene::FrameRecord& frame : frames) {
    v1::SceneFrame* out = response->add_frames();
    out->set_index(frame.index);
    out->set_name(absl::StrCat(MakeName("scenes", id), "/frames/", frame.index));
    out->set_has_rgb(std::filesystem::exists(log.images_dir() / frame.rgb_filename, error));
    out->set_has_depth(std::filesystem::exists(log.images_dir() / frame.depth_filename, error));
    out->set_has_mask(log.HasMask(frame.index));
    out->set_has_rendered_depth(log.HasRenderedDepth(frame.index));
    out->set_timestamp_ns(frame.timestamp_ns);
  }
  return absl::OkStatus();
}

grpc::Status SceneServiceImpl::DeleteScene(grpc::ServerContext*,
                                           const v1::DeleteSceneRequest* request,
                                           v1::DeleteSceneResponse*) {
  absl::StatusOr<std::string> id = ParseName(request->name(), "scenes", "name");
  if (!id.ok()) return ToGrpcStatus(id.status());
  return ToGrpcStatus(scenes_->Delete(*id));
}

}  // namespace don::server
