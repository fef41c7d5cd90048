#pragma once
// Simulation only: the server's side of GraspPointRequest.simulated_trial
// (proto/don/v1/grasping.proto). The trial itself, the ground-truth click, the arrangement and
// the score, is core's (core/sim_robot/sim_trial.h), the same `don grasp --trials` runs; this
// class holds what the server adds: the simulated robot, when the backend is the simulator
// (the seam through which product code reaches simulation, set by DonServer; no casts), and
// the object library the trials load the clicked object from.
//
// Thread-safe (an internal mutex guards the library); the functions that take the robot
// mutate its world, so the caller must hold the robot (RobotOwner lease).

#include <cstdint>
#include <mutex>
#include <optional>
#include <string>
#include <vector>

#include "absl/status/statusor.h"
#include "core/sim_robot/sim_trial.h"
#include "core/sim_robot/sim_robot.h"
#include "core/sim/object_library.h"

namespace don::server {

class SimulatedTrials {
 public:
  /// `robot`: the server's robot when it is the simulated one, else nullptr (then every
  /// simulated trial is FAILED_PRECONDITION). Must outlive this object.
  explicit SimulatedTrials(robot::SimRobot* robot) : robot_(robot) {}

  /// The simulated robot, or nullptr on another backend.
  robot::SimRobot* robot() const { return robot_; }

  /// True when the robot is the simulated one and its table holds no object: a GraspPoint can
  /// only answer NO_MATCH (the caller holds the robot).
  bool TableIsEmpty() const;

  /// What a GraspPointRequest.simulated_trial asks for (proto/don/v1/grasping.proto), in
  /// core's terms: `keypoint` is `don grasp --reference-keypoint`, `trial_object` one of its
  /// --trial-objects, `distractors` its --distractors.
  struct Request {
    uint32_t seed = 1;
    double deformation = 0;
    std::string keypoint;
    std::string trial_object;
    std::vector<std::string> distractors;
  };

  /// The trial for `request` from the reference's `clicked` point, built as `don grasp` builds
  /// it (grasp::TrialTargets, grasp::ValidateTrialSetup). Errors are core's and the object
  /// library's, their message prefixed with the request field they concern
  /// ("simulated_trial.trial_object: ..."); an inconsistent request is INVALID_ARGUMENT.
  absl::StatusOr<grasp::TrialSetup> Setup(const grasp::ClickedPoint& clicked,
                                          const Request& request);

 private:
  robot::SimRobot* robot_;
  std::mutex mutex_;
  std::optional<sim::ObjectLibrary> library_;  // created on first use
};

/// `request`'s deformation checked as core checks it (grasp::ValidateTrialSetup), the message
/// naming the request's field.
absl::Status CheckSimulatedTrialDeformation(double deformation);

}  // namespace don::server
