#include "server/scene_processing.h"

#include <algorithm>
#include <atomic>
#include <cmath>

#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"
#include "core/common/status_macros.h"
#include "core/fusion/scene_processor.h"
#include "google/protobuf/util/json_util.h"
#include "proto/don/v1/jobs.pb.h"
#include "server/log.h"
#include "server/resource_names.h"

namespace don::server {
namespace {

constexpr double kDefaultVoxelMm = 3.0;

// The request's workspace overrides (unset fields: estimated from the scan).
fusion::WorkspaceOptions WorkspaceFromRequest(const v1::ProcessSceneRequest& request) {
  fusion::WorkspaceOptions workspace;
  if (request.has_workspace_centre_w()) {
    const v1::Vector3& c = request.workspace_centre_w();
    workspace.centre_W = Eigen::Vector3d(c.x(), c.y(), c.z());
  }
  if (request.has_up_w()) {
    const v1::Vector3& up = request.up_w();
    workspace.up_W = Eigen::Vector3d(up.x(), up.y(), up.z());
  }
  if (request.workspace_radius_m() != 0) workspace.radius_m = request.workspace_radius_m();
  return workspace;
}

}  // namespace

absl::Status ValidateProcessSceneRequest(const v1::ProcessSceneRequest& request,
                                         SceneStore& scenes) {
  if (request.request_id().size() > 128) {
    return absl::InvalidArgumentError("request_id has more than 128 characters");
  }
  DON_ASSIGN_OR_RETURN(const std::string id, ParseName(request.scene(), "scenes", "scene"));
  if (request.voxel_size_mm() != 0 &&
      !(request.voxel_size_mm() >= 0.5 && request.voxel_size_mm() <= 50.0)) {
    return absl::InvalidArgumentError(absl::StrFormat(
        "voxel_size_mm is %g; it must be in [0.5, 50] (0 = %g)", request.voxel_size_mm(),
        kDefaultVoxelMm));
  }
  const absl::Status workspace = fusion::ValidateWorkspaceOptions(WorkspaceFromRequest(request));
  if (!workspace.ok()) {
    // Name the request's fields.
    return absl::InvalidArgumentError(absl::StrCat(
        "workspace_centre_w / up_w / workspace_radius_m: ", workspace.message()));
  }
  absl::StatusOr<SceneRecord> record = scenes.Get(id);
  if (!record.ok()) {
    return absl::Status(record.status().code(),
                        absl::StrCat("scene: ", record.status().message()));
  }
  return absl::OkStatus();
}

absl::Status SceneProcessingRunner::Run(JobContext& context) {
  v1::ProcessSceneRequest request;
  const auto parsed = google::protobuf::util::JsonStringToMessage(context.params(), &request);
  if (!parsed.ok()) {
    return absl::DataLossError(
        absl::StrCat("job params are not a ProcessSceneRequest: ", parsed.ToString()));
  }
  DON_ASSIGN_OR_RETURN(const std::string id, ParseName(request.scene(), "scenes", "scene"));
  // The scene may have been deleted while the job was queued.
  DON_RETURN_IF_ERROR(scenes_->Get(id).status());
  DON_ASSIGN_OR_RETURN(const std::filesystem::path dir, scenes_->SceneDir(id));
  DON_RETURN_IF_ERROR(context.ReportProgress(0.0, "starting"));

  fusion::ProcessOptions options;
  options.fusion.voxel_size_m =
      1e-3 * (request.voxel_size_mm() == 0 ? kDefaultVoxelMm : request.voxel_size_mm());
  options.workspace = WorkspaceFromRequest(request);
  options.num_threads = num_threads_;
  options.force = request.force();
  // Fusion is about half of the work and rendering the other half; report both as one bar.
  // The callback cannot stop ProcessScene, so its status is only recorded.
  auto progress = [&](const char* step, int done, int total) {
    const bool fusion = std::string(step) == "fusion";
    const double part = total > 0 ? static_cast<double>(done) / total : 1.0;
    (void)context.ReportProgress(fusion ? 0.5 * part : 0.5 + 0.5 * part,
                                 absl::StrFormat("%s: frame %d/%d", step, done, total));
  };
  DON_ASSIGN_OR_RETURN(const fusion::ProcessReport report,
                       fusion::ProcessScene(dir, options, progress));

  v1::ProcessSceneResult result;
  result.set_scene(request.scene());
  result.set_frames(report.frames);
  result.set_frames_fused(report.frames_fused);
  result.set_objects(report.objects);
  result.set_frames_with_empty_mask(report.frames_with_empty_mask);
  result.set_mesh_vertices(report.mesh_vertices);
  result.set_mesh_triangles(report.mesh_triangles);
  result.set_fusion_s(report.fusion_seconds);
  result.set_change_detection_s(report.change_detection_seconds);
  result.set_render_s(report.render_seconds);
  result.set_total_s(report.total_seconds);
  result.set_fusion_skipped(report.fusion_skipped);
  result.set_render_skipped(report.render_skipped);
  auto* centre = result.mutable_workspace_centre_w();
  centre->set_x(report.workspace.centre_W.x());
  centre->set_y(report.workspace.centre_W.y());
  centre->set_z(report.workspace.centre_W.z());
  result.set_workspace_estimated(report.workspace.centre_estimated);
  if (!report.render_skipped) {
    auto* normal = result.mutable_table_normal_w();
    normal->set_x(report.table_normal_W.x());
    normal->set_y(report.table_normal_W.y());
    normal->set_z(report.table_normal_W.z());
  }
  std::string result_json;
  if (!google::protobuf::util::MessageToJsonString(result, &result_json).ok()) {
    return absl::InternalError("cannot serialise the job result");
  }
  DON_RETURN_IF_ERROR(context.SetResult(result_json));
  LogEvent("scene_processed", {{"scene", request.scene()},
                               {"job", MakeName("jobs", context.id())},
                               {"frames", absl::StrCat(report.frames)},
                               {"objects", absl::StrCat(report.objects)},
                               {"seconds", absl::StrFormat("%.2f", report.total_seconds)}});
  return absl::OkStatus();
}

}  // namespace don::server
