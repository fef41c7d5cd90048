#pragma once
// Simulation only: GraspPoint trials on the simulated robot, scored with simulator ground
// truth. The one trial `don grasp --trials` runs and GraspingService runs for
// GraspPointRequest.simulated_trial:
//
//   1. ClickedPointFromGroundTruth: which object, and which point of its undeformed surface (in
//      its frame O), a pixel of a collected frame shows (the scene's ground_truth/ folder).
//   2. ArrangeTrial: replaces the objects on the simulated table with the target (if present)
//      and the distractors, at random poses with a random deformation, relights, reseeds the
//      sensor noise, and says where the clicked point is now (W). Everything from one seed,
//      so a trial is reproducible whatever ran before it: trial k of `don grasp --seed S` is
//      GraspPoint's simulated_trial with seed S + k.
//   3. RunGraspTrial: 2, then GraspPipeline::Run, then ScoreTrial (grasp_trial.h).
//
// Ground truth is read only for arranging and scoring: the located point and the grasp come
// from the matcher and the camera as in any GraspPoint. Frames: W robot base, O object.
// Metres. Functions that take the robot mutate its world: the caller holds the robot.

#include <cstdint>
#include <filesystem>
#include <memory>
#include <optional>
#include <string>
#include <vector>

#include "Eigen/Core"
#include "absl/status/statusor.h"
#include "core/grasp/grasp_pipeline.h"
#include "core/grasp/grasp_trial.h"
#include "core/sim_robot/sim_robot.h"
#include "core/sim/object_library.h"

namespace don::grasp {

struct ClickedPoint {
  std::string object_name;                        ///< object library name
  int instance_id = 0;                            ///< in the collected scene
  Eigen::Vector3f p_O = Eigen::Vector3f::Zero();  ///< on the undeformed surface, frame O
};

/// The ground truth of pixel (u, v) of frame `index` of the scene in `scene_dir`.
/// FAILED_PRECONDITION if the scene has no ground truth for the frame (e.g. an imported scene),
/// the pixel is outside it or shows no object; DATA_LOSS for a broken world.yaml.
absl::StatusOr<ClickedPoint> ClickedPointFromGroundTruth(const std::filesystem::path& scene_dir,
                                                         int index, int u, int v);

/// The target of a trial: an object and a point of its undeformed surface.
struct TrialObject {
  std::shared_ptr<const sim::ObjectModel> model;
  Eigen::Vector3f p_O = Eigen::Vector3f::Zero();
};

/// A class-general reference (scenario ii): the ground-truth projection of keypoint `name`
/// (core/sim/keypoints.h, e.g. "heel") in frame `index` of a collected scene, standing in for
/// a user who clicks it. INVALID_ARGUMENT quoting the name and listing the valid ones when no
/// object of the scene has it, or when it is hidden in that frame.
struct KeypointClick {
  std::string object_name;
  int u = -1, v = -1;
};
absl::StatusOr<KeypointClick> ReferenceKeypointPixel(const std::filesystem::path& scene_dir,
                                                     int index, const std::string& name,
                                                     const sim::ObjectLibrary& library);

/// What the trials aim at, used in turn (trial k: targets[k % size]). Without
/// `trial_objects`: the clicked object and point, or with `reference_keypoint` that object's
/// keypoint of that name. With `trial_objects` (needs `reference_keypoint`): each named
/// instance and its same-named keypoint. INVALID_ARGUMENT naming the object or keypoint.
absl::StatusOr<std::vector<TrialObject>> TrialTargets(
    const sim::ObjectLibrary& library, const ClickedPoint& clicked,
    const std::string& reference_keypoint, const std::vector<std::string>& trial_objects);

struct TrialSetup {
  std::optional<TrialObject> target;  ///< absent: a trial without the target (NO_MATCH right)
  std::vector<std::shared_ptr<const sim::ObjectModel>> distractors;  ///< placed with it
  double deformation = 0.6;                                          ///< strength, in [0, 1]
  uint32_t seed = 1;  ///< placement, deformation, lighting and sensor noise
};

/// OK, or INVALID_ARGUMENT naming `deformation` or `distractors` (one that is the target).
absl::Status ValidateTrialSetup(const TrialSetup& setup);

struct TrialArrangement {
  /// What was placed: "toy_train (bend ..., twist ...)" for the target (or "no target"), then
  /// ", with NAME, NAME" for the distractors when the target is there.
  std::string description;
  TrialTruth truth;
  int target_instance = -1;  ///< the target's instance id on the table (-1: absent)
};

/// Rearranges `robot`'s table for one trial (step 2). Errors of ValidateTrialSetup, and the
/// world's when 50 seeded draws cannot place every object.
absl::StatusOr<TrialArrangement> ArrangeTrial(robot::SimRobot& robot, const TrialSetup& setup);

struct GraspTrialResult {
  TrialArrangement arrangement;
  GraspPointOutcome outcome;
  TrialScore score;
};

/// One trial (step 3): arrange, run `pipeline` on `robot` with `matcher`, score.
absl::StatusOr<GraspTrialResult> RunGraspTrial(robot::SimRobot& robot,
                                               const GraspPipeline& pipeline,
                                               const Matcher& matcher, const TrialSetup& setup);

}  // namespace don::grasp
