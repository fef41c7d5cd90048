#include "server/scene_collector.h"

#include <algorithm>
#include <filesystem>
#include <functional>
#include <random>
#include <set>

#include "absl/strings/escaping.h"
#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"
#include "core/common/status_macros.h"
#include "core/sim_robot/collect.h"
#include "core/scene/scene_log.h"
#include "core/sim/contact_sheet.h"
#include "google/protobuf/util/json_util.h"
#include "proto/don/v1/jobs.pb.h"
#include "server/log.h"
#include "server/resource_names.h"

namespace don::server {

namespace {

struct CollectPlan {
  std::vector<std::string> objects;
  int scene_count = 1;
  int objects_per_scene = 1;
  double deformation = 0;
  double scan_duration_s = 70;
  uint32_t seed = 1;
};

CollectPlan PlanFor(const v1::CollectScenesRequest& request, const std::string& job_id) {
  CollectPlan plan;
  plan.objects.assign(request.objects().begin(), request.objects().end());
  plan.scene_count = request.scene_count() == 0 ? 1 : request.scene_count();
  plan.objects_per_scene = request.objects_per_scene() == 0 ? static_cast<int>(plan.objects.size())
                                                            : request.objects_per_scene();
  plan.deformation = request.deformation();
  plan.scan_duration_s = request.scan_duration_s() == 0 ? 70.0 : request.scan_duration_s();
  // Seed 0: derived from the job id, so that a job's scenes are reproducible from its record.
  plan.seed = request.seed() != 0 ? request.seed()
                                  : static_cast<uint32_t>(std::hash<std::string>{}(job_id) | 1u);
  return plan;
}

}  // namespace

absl::Status ValidateCollectScenesRequest(const v1::CollectScenesRequest& request,
                                          const sim::ObjectLibrary& library) {
  if (request.request_id().size() > 128) {
    return absl::InvalidArgumentError("request_id has more than 128 characters");
  }
  if (request.objects().empty()) {
    return absl::InvalidArgumentError("objects: at least one object library name is required");
  }
  std::set<std::string> known;
  for (const sim::ObjectInfo& info : library.List()) known.insert(info.name);
  for (int i = 0; i < request.objects_size(); ++i) {
    if (known.count(request.objects(i)) == 0) {
      return absl::InvalidArgumentError(
          absl::StrFormat("objects[%d]: \"%s\" is not in the object library (%d objects available)",
                          i, absl::CHexEscape(request.objects(i)), known.size()));
    }
  }
  if (request.scene_count() < 0 || request.scene_count() > 100) {
    return absl::InvalidArgumentError(
        absl::StrFormat("scene_count is %d; it must be 1..100 (0 = 1)", request.scene_count()));
  }
  if (request.objects_per_scene() < 0 || request.objects_per_scene() > 8 ||
      request.objects_per_scene() > request.objects_size()) {
    return absl::InvalidArgumentError(
        absl::StrFormat("objects_per_scene is %d; it must be 1..min(8, %d objects given) (0 = all)",
                        request.objects_per_scene(), request.objects_size()));
  }
  if (request.objects_per_scene() == 0 && request.objects_size() > 8) {
    return absl::InvalidArgumentError(absl::StrFormat(
        "objects_per_scene: %d objects given, at most 8 fit a scene; set objects_per_scene",
        request.objects_size()));
  }
  if (!(request.deformation() >= 0.0 && request.deformation() <= 1.0)) {
    return absl::InvalidArgumentError(
        absl::StrFormat("deformation is %g; it must be in [0, 1]", request.deformation()));
  }
  if (request.scan_duration_s() != 0 &&
      !(request.scan_duration_s() >= 0.1 && request.scan_duration_s() <= 600.0)) {
    return absl::InvalidArgumentError(absl::StrFormat(
        "scan_duration_s is %g; it must be in [0.1, 600] (0 = 70)", request.scan_duration_s()));
  }
  return absl::OkStatus();
}

absl::Status ValidateScanTableRequest(const v1::CollectScenesRequest& request) {
  if (request.request_id().size() > 128) {
    return absl::InvalidArgumentError("request_id has more than 128 characters");
  }
  if (!request.objects().empty()) return absl::FailedPreconditionError(kCollectNeedsSimMessage);
  if (request.scene_count() < 0 || request.scene_count() > 1) {
    return absl::InvalidArgumentError(absl::StrFormat(
        "scene_count is %d; through a robot bridge a job scans the table once (0 or 1)",
        request.scene_count()));
  }
  if (request.objects_per_scene() != 0) {
    return absl::InvalidArgumentError(absl::StrFormat(
        "objects_per_scene is %d; it must be 0 through a robot bridge (no objects are placed)",
        request.objects_per_scene()));
  }
  if (request.deformation() != 0.0) {
    return absl::InvalidArgumentError(absl::StrFormat(
        "deformation is %g; it must be 0 through a robot bridge (no objects are placed)",
        request.deformation()));
  }
  if (request.scan_duration_s() != 0 &&
      !(request.scan_duration_s() >= 0.1 && request.scan_duration_s() <= 600.0)) {
    return absl::InvalidArgumentError(absl::StrFormat(
        "scan_duration_s is %g; it must be in [0.1, 600] (0 = 70)", request.scan_duration_s()));
  }
  return absl::OkStatus();
}

absl::Status SceneCollector::Validate(const v1::CollectScenesRequest& request) const {
  return robot_ != nullptr ? ValidateCollectScenesRequest(request, library_)
                           : ValidateScanTableRequest(request);
}

absl::Status SceneCollector::Run(JobContext& context) {
  v1::CollectScenesRequest request;
  const auto parsed = google::protobuf::util::JsonStringToMessage(context.params(), &request);
  if (!parsed.ok()) {
    return absl::DataLossError(
        absl::StrCat("job params are not a CollectScenesRequest: ", parsed.ToString()));
  }
  // The params were validated at submission, but a job recorded by a server with another
  // backend may come back after a restart.
  DON_RETURN_IF_ERROR(Validate(request));
  const CollectPlan plan = PlanFor(request, context.id());
  std::vector<std::shared_ptr<const sim::ObjectModel>> models;
  for (const std::string& name : plan.objects) {
    DON_ASSIGN_OR_RETURN(auto model, library_.Load(name));
    models.push_back(model);
  }

  DON_RETURN_IF_ERROR(context.ReportProgress(0.0, "waiting for the robot"));
  DON_ASSIGN_OR_RETURN(
      RobotOwner::Lease lease,
      owner_->Acquire(MakeName("jobs", context.id()), [&] { return context.stop_requested(); }));
  std::mt19937 rng(plan.seed);
  robot::CollectSceneOptions collect_options;
  collect_options.objects_per_scene = plan.objects_per_scene;
  collect_options.deformation = plan.deformation;
  collect_options.duration_s = plan.scan_duration_s;
  v1::CollectScenesResult result;
  for (int s = 0; s < plan.scene_count; ++s) {
    const std::string scene_id = NewId();
    DON_ASSIGN_OR_RETURN(const std::filesystem::path staging, scenes_->MakeStagingDir(scene_id));
    absl::StatusOr<robot::CollectedScene> collected =
        [&]() -> absl::StatusOr<robot::CollectedScene> {
      DON_ASSIGN_OR_RETURN(scene::SceneLog log,
                           scene::SceneLog::Create(staging, lease.robot().camera()));
      const auto progress = [&](int done, int total) -> absl::Status {
        const double fraction =
            (s + static_cast<double>(done) / std::max(1, total)) / plan.scene_count;
        return context.ReportProgress(
            fraction,
            absl::StrFormat("scene %d/%d: frame %d/%d", s + 1, plan.scene_count, done, total));
      };
      if (robot_ == nullptr) {
        // Not simulated: scan the table as it is, around the workspace centre.
        robot::ScanTrajectoryOptions trajectory_options;
        trajectory_options.duration_s = collect_options.duration_s;
        trajectory_options.target_W = workspace_centre_W_;
        const std::vector<robot::TimedPose> trajectory =
            robot::MakeScanTrajectory(trajectory_options, &rng);
        robot::CollectedScene scene;
        DON_ASSIGN_OR_RETURN(
            scene.scan,
            robot::ScanScene(lease.robot(), trajectory, collect_options.selection, &log,
                             [&](int, const robot::RgbdFrame&, int done, int total) {
                               return progress(done, total);
                             }));
        return scene;
      }
      // robot_ is the robot the lease holds (the simulated one, for its world and ground truth).
      DON_ASSIGN_OR_RETURN(
          robot::CollectedScene scene,
          robot::CollectScene(*robot_, models, collect_options, &rng, &log, progress));
      DON_RETURN_IF_ERROR(sim::WriteContactSheet(log, staging / "contact_sheet.png"));
      return scene;
    }();
    if (!collected.ok()) {
      scenes_->DiscardStaging(scene_id);
      return collected.status();
    }
    const robot::ScanSummary* summary = &collected->scan;
    SceneRecord record;
    record.id = scene_id;
    record.job_id = context.id();
    record.objects = collected->objects;
    record.frame_count = summary->kept_frames;
    record.create_time_ns = NowNs();
    if (absl::Status committed = scenes_->Commit(record); !committed.ok()) {
      scenes_->DiscardStaging(scene_id);
      return committed;
    }
    LogEvent("scene_collected", {{"scene", MakeName("scenes", scene_id)},
                                 {"job", MakeName("jobs", context.id())},
                                 {"frames", absl::StrCat(summary->kept_frames)},
                                 {"trajectory_poses", absl::StrCat(summary->trajectory_poses)},
                                 {"seconds", absl::StrFormat("%.2f", summary->seconds)}});
    result.add_scenes(MakeName("scenes", scene_id));
    std::string result_json;
    if (!google::protobuf::util::MessageToJsonString(result, &result_json).ok()) {
      return absl::InternalError("cannot serialise the job result");
    }
    DON_RETURN_IF_ERROR(context.SetResult(result_json));
  }
  return absl::OkStatus();
}

}  // namespace don::server
