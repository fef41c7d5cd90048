#pragma once
// The CollectScenes job: arranges objects on the simulated table, scans each arrangement with
// the robot's wrist camera (robot::ScanScene) and stores one scene per arrangement in the
// SceneStore, with the simulator's ground truth beside it (<scene>/ground_truth/) and a
// contact sheet (<scene>/contact_sheet.png, sim::WriteContactSheet). The per-scene sequence is
// core's robot::CollectScene, shared with `don collect`.
//
// The job waits for the robot (RobotOwner::Acquire) and holds it for the whole collection.
// An e-stop fails the job (the robot's FAILED_PRECONDITION); a cancel stops it within one frame.
// Scenes finished before a failure or cancel are kept and listed in the job's result; the scene
// being scanned is discarded.

#include <memory>
#include <string>

#include "absl/status/status.h"
#include "core/robot/sim_robot.h"
#include "core/sim/object_library.h"
#include "proto/don/v1/scenes.pb.h"
#include "server/job_queue.h"
#include "server/robot_owner.h"
#include "server/scene_store.h"

namespace don::server {

inline constexpr char kCollectScenesJobType[] = "collect_scenes";

/// INVALID_ARGUMENT naming the field at fault (objects[i] unknown to `library`, counts out of
/// range, ...).
absl::Status ValidateCollectScenesRequest(const v1::CollectScenesRequest& request,
                                          const sim::ObjectLibrary& library);

class SceneCollector {
 public:
  /// All pointers must outlive the collector. `robot` is the simulated robot `owner` owns.
  SceneCollector(RobotOwner* owner, robot::SimRobot* robot, sim::ObjectLibrary library,
                 SceneStore* scenes)
      : owner_(owner), robot_(robot), library_(std::move(library)), scenes_(scenes) {}

  /// The job handler (params: CollectScenesRequest as JSON).
  absl::Status Run(JobContext& context);

  const sim::ObjectLibrary& library() const { return library_; }

 private:
  RobotOwner* owner_;
  robot::SimRobot* robot_;
  sim::ObjectLibrary library_;
  SceneStore* scenes_;
};

}  // namespace don::server
