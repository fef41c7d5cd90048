#include "core/sim_robot/collect.h"

#include <algorithm>

#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"
#include "core/common/status_macros.h"
#include "core/sim/ground_truth.h"
#include "core/robot/scan_trajectory.h"

namespace don::robot {

absl::StatusOr<CollectedScene> CollectScene(
    SimRobot& robot, const std::vector<std::shared_ptr<const sim::ObjectModel>>& models,
    const CollectSceneOptions& options, std::mt19937* rng, scene::SceneLog* log,
    const CollectProgressCallback& progress) {
  DON_CHECK(rng != nullptr && log != nullptr);
  if (models.empty()) return absl::InvalidArgumentError("CollectScene needs at least one model");
  const int count =
      options.objects_per_scene == 0 ? static_cast<int>(models.size()) : options.objects_per_scene;
  if (count < 1 || count > static_cast<int>(models.size())) {
    return absl::InvalidArgumentError(
        absl::StrFormat("objects_per_scene is %d; it must be 1..%d (the models given)",
                        options.objects_per_scene, models.size()));
  }

  // This scene's objects, arrangement, deformation and light.
  std::vector<std::shared_ptr<const sim::ObjectModel>> chosen = models;
  std::shuffle(chosen.begin(), chosen.end(), *rng);
  chosen.resize(count);
  sim::SimWorld& world = robot.world();
  DON_RETURN_IF_ERROR(world.PlaceRandomly(chosen, options.deformation, rng));
  world.set_lighting(sim::SimWorld::RandomLighting(rng));
  DON_RETURN_IF_ERROR(world.Commit());

  robot::ScanTrajectoryOptions trajectory_options;
  trajectory_options.duration_s = options.duration_s;
  trajectory_options.target_W = world.workspace_centre_W();
  const std::vector<robot::TimedPose> trajectory = robot::MakeScanTrajectory(trajectory_options, rng);

  DON_RETURN_IF_ERROR(world.WriteDescription(log->ground_truth_dir() / "world.yaml"));
  CollectedScene collected;
  DON_ASSIGN_OR_RETURN(
      collected.scan,
      ScanScene(robot, trajectory, options.selection, log,
                [&](int index, const RgbdFrame&, int done, int total) -> absl::Status {
                  DON_RETURN_IF_ERROR(sim::WriteGroundTruthFrame(log->ground_truth_dir(), index,
                                                                 robot.last_ground_truth()));
                  return progress ? progress(done, total) : absl::OkStatus();
                }));
  for (const sim::PlacedObject& object : world.objects()) {
    collected.objects.push_back(object.model->name);
    collected.object_descriptions.push_back(
        absl::StrCat(object.model->name, " (", object.deformation.DebugString(), ")"));
  }
  // What the operator put on the table (not simulator ground truth: a lab records this too).
  DON_RETURN_IF_ERROR(log->WriteObjectLabels(collected.objects));
  return collected;
}

}  // namespace don::robot
