#pragma once
// Collecting one simulated scene: the sequence `don collect` and the server's CollectScenes job
// share.
//
//   1. choose `objects_per_scene` of the given models (a random subset, random order),
//   2. place them on the table at random with a random deformation (SimWorld::PlaceRandomly),
//   3. change the light (SimWorld::RandomLighting) and rebuild the ray-casting scene (Commit),
//   4. draw a scan trajectory around the workspace centre (robot::MakeScanTrajectory),
//   5. write the world's description to <scene>/ground_truth/world.yaml,
//   6. scan (robot::ScanScene), writing each kept frame's simulator ground truth beside it
//      (sim::WriteGroundTruthFrame into <scene>/ground_truth/).
//
// All randomness comes from `rng`, drawn in this order, so a seed reproduces a scene. Frames
// are in the robot's camera; poses are X_WC (W = robot base). Not thread-safe: the robot's
// world is mutated, so the caller must own the robot for the whole call.

#include <functional>
#include <memory>
#include <random>
#include <string>
#include <vector>

#include "absl/status/statusor.h"
#include "core/robot/scan.h"
#include "core/sim_robot/sim_robot.h"
#include "core/scene/frame_selection.h"
#include "core/scene/scene_log.h"
#include "core/sim/object_library.h"

namespace don::robot {

struct CollectSceneOptions {
  /// Objects placed in the scene, 1..models.size(); 0 = all of the given models.
  int objects_per_scene = 0;
  /// Deformation strength, 0 (rigid) .. 1.
  double deformation = 0.0;
  /// Length of the scan trajectory, seconds (the paper's scans take about 70 s).
  double duration_s = 70.0;
  /// Keyframe selection along the trajectory.
  scene::FrameSelectionOptions selection;
};

struct CollectedScene {
  ScanSummary scan;
  /// Object library names of the placed objects, in placement order.
  std::vector<std::string> objects;
  /// The same objects with their deformations, for logs: "mug (bend 0.12 ...)".
  std::vector<std::string> object_descriptions;
};

/// Called after each captured frame with (frames done, frames total); a non-OK status stops
/// the scan and is returned by CollectScene.
using CollectProgressCallback = std::function<absl::Status(int done, int total)>;

/// Arranges, lights and scans one scene into `log` (empty, created for `robot.camera()`).
/// INVALID_ARGUMENT if `models` is empty or objects_per_scene exceeds it; otherwise fails with
/// the world's or the robot's status (e.g. FAILED_PRECONDITION when e-stopped). Frames written
/// before a failure stay in the log; discarding it is the caller's choice.
absl::StatusOr<CollectedScene> CollectScene(
    SimRobot& robot, const std::vector<std::shared_ptr<const sim::ObjectModel>>& models,
    const CollectSceneOptions& options, std::mt19937* rng, scene::SceneLog* log,
    const CollectProgressCallback& progress = nullptr);

}  // namespace don::robot
