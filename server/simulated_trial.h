#pragma once
// Simulation only: GraspPoint trials in new configurations of the object, scored with simulator
// ground truth (GraspPointRequest.simulated_trial, proto/don/v1/grasping.proto). The same trial
// `don grasp --trials` runs locally, for a server whose robot is the simulated one.
//
//   1. ClickedPointFromGroundTruth: which object, and which point of its undeformed surface (in
//      its frame O), a pixel of a collected frame shows (the scene's ground_truth/ folder).
//   2. SimulatedTrials::Arrange: clears the simulated table, places that object alone at a
//      random pose with a random deformation, relights, and returns where the point is now (W).
//   3. ScoreSimulatedTrial: the located point's error and the executed grasp's distance from
//      the true point, and success (held, within the success radius).
//
// Ground truth is read only here, for scoring: the located point and the grasp come from the
// model and the camera as in any GraspPoint. Frames: W robot base, O object, G gripper (y_G the
// closing direction); metres.
//
// SimulatedTrials is thread-safe (an internal mutex); Arrange mutates the robot's world, so the
// caller must hold the robot (RobotOwner lease).

#include <filesystem>
#include <memory>
#include <mutex>
#include <optional>
#include <string>

#include "Eigen/Core"
#include "absl/status/statusor.h"
#include "core/geometry/rigid_transform.h"
#include "core/robot/robot.h"
#include "core/robot/sim_robot.h"
#include "core/sim/object_library.h"

namespace don::server {

struct ClickedPoint {
  std::string object_name;  ///< object library name
  Eigen::Vector3f p_O;      ///< the point on the undeformed surface, object frame O
};

/// The ground truth of pixel (u, v) of frame `index` of the scene in `scene_dir`.
/// FAILED_PRECONDITION if the scene has no ground truth for the frame (e.g. an imported scene),
/// or the pixel shows no object.
absl::StatusOr<ClickedPoint> ClickedPointFromGroundTruth(const std::filesystem::path& scene_dir,
                                                         int index, int u, int v);

struct SimulatedArrangement {
  std::string object;         ///< "toy_train (bend ..., twist ...)"
  Eigen::Vector3d p_W_true;   ///< the clicked point in this configuration
};

class SimulatedTrials {
 public:
  /// Places `point`'s object alone on `robot`'s table (random pose, deformation of strength
  /// `deformation` in [0, 1], new lighting; all from `seed`).
  absl::StatusOr<SimulatedArrangement> Arrange(robot::SimRobot& robot, const ClickedPoint& point,
                                               uint32_t seed, double deformation);

 private:
  std::mutex mutex_;
  std::optional<sim::ObjectLibrary> library_;  // created on first use
};

struct SimulatedTrialScore {
  std::optional<double> point_error_m;  ///< |p_W_located - p_W_true|, when located
  std::optional<double> grasp_error_m;  ///< p_W_true to the finger-contact segment
  bool success = false;
};

/// `p_W_located`: the triangulated point (none if not located). `executed`: whether the grasp
/// ran; `X_WG` and `grasp` its pose and the robot's report. Success: executed, held, and
/// grasp_error_m <= `success_radius_m`. The grasped point is measured against the segment
/// between the two finger contacts, not their midpoint: a pinch of a 4 cm wide part has both
/// fingers 2 cm from a target on its top, yet grasps exactly that point.
SimulatedTrialScore ScoreSimulatedTrial(const Eigen::Vector3d& p_W_true,
                                        const std::optional<Eigen::Vector3d>& p_W_located,
                                        bool executed, const geometry::RigidTransform& X_WG,
                                        const robot::GraspOutcome& grasp,
                                        double success_radius_m);

}  // namespace don::server
