#pragma once
// The CollectScenes job, in one of two modes chosen by the robot backend:
// - simulated robot: arranges objects on the simulated table, scans each arrangement with the
//   robot's wrist camera (robot::ScanScene) and stores one scene per arrangement in the
//   SceneStore, with the simulator's ground truth beside it (<scene>/ground_truth/) and a
//   contact sheet (<scene>/contact_sheet.png, sim::WriteContactSheet). The per-scene sequence is
//   core's robot::CollectScene, shared with `don collect`.
// - any other robot (a RobotBridge): nobody can rearrange the table from here, so the job scans
//   what is on it once, along the same kind of scan trajectory around the workspace centre, and
//   stores one scene with no ground truth and no contact sheet. Requests that name objects are
//   refused with FAILED_PRECONDITION (kCollectNeedsSimMessage).
//
// The job waits for the robot (RobotOwner::Acquire) and holds it for the whole collection.
// An e-stop fails the job (the robot's FAILED_PRECONDITION); a cancel stops it within one frame.
// Scenes finished before a failure or cancel are kept and listed in the job's result; the scene
// being scanned is discarded.

#include <memory>
#include <string>

#include "absl/status/status.h"
#include "core/sim_robot/sim_robot.h"
#include "core/sim/object_library.h"
#include "proto/don/v1/scenes.pb.h"
#include "server/job_queue.h"
#include "server/robot_owner.h"
#include "server/scene_store.h"

namespace don::server {

inline constexpr char kCollectScenesJobType[] = "collect_scenes";

/// Why a server whose robot is not the simulator (--robot=bridge:...) refuses a CollectScenes
/// request that names objects (FAILED_PRECONDITION).
inline constexpr char kCollectNeedsSimMessage[] =
    "objects: placing objects needs the simulated robot (--robot=sim), which arranges the "
    "simulator's objects between scenes and records its ground truth; through a robot bridge, "
    "CollectScenes scans what is on the table: leave objects empty (one scene per job), or "
    "upload your own scans with SceneService.ImportScene";

/// For the simulated robot: INVALID_ARGUMENT naming the field at fault (objects[i] unknown to
/// `library`, counts out of range, ...).
absl::Status ValidateCollectScenesRequest(const v1::CollectScenesRequest& request,
                                          const sim::ObjectLibrary& library);

/// For a robot that is not simulated (scans the table as it is): FAILED_PRECONDITION if objects
/// are named (kCollectNeedsSimMessage); INVALID_ARGUMENT naming the field for scene_count > 1,
/// objects_per_scene or deformation set, or a scan duration out of range.
absl::Status ValidateScanTableRequest(const v1::CollectScenesRequest& request);

class SceneCollector {
 public:
  /// All pointers must outlive the collector. `sim_robot` is the simulated robot `owner` owns,
  /// or null when the owner's robot is another backend (scans the table as it is, gazing at
  /// `workspace_centre_W`, metres in W).
  SceneCollector(RobotOwner* owner, robot::SimRobot* sim_robot, sim::ObjectLibrary library,
                 SceneStore* scenes, const Eigen::Vector3d& workspace_centre_W)
      : owner_(owner), robot_(sim_robot), library_(std::move(library)), scenes_(scenes),
        workspace_centre_W_(workspace_centre_W) {}

  /// The request check for this collector's mode (see the two functions above).
  absl::Status Validate(const v1::CollectScenesRequest& request) const;
  /// The job handler (params: CollectScenesRequest as JSON).
  absl::Status Run(JobContext& context);

  const sim::ObjectLibrary& library() const { return library_; }

 private:
  RobotOwner* owner_;
  robot::SimRobot* robot_;  ///< null: not simulated
  sim::ObjectLibrary library_;
  SceneStore* scenes_;
  Eigen::Vector3d workspace_centre_W_;
};

}  // namespace don::server
