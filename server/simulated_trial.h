#pragma once
// Simulation only: the server's side of GraspPointRequest.simulated_trial
// (proto/don/v1/grasping.proto). The trial itself, the ground-truth click, the arrangement and
// the score, is core's (core/grasp/sim_trial.h), the same `don grasp --trials` runs; this
// class holds what the server adds: the simulated robot, when the backend is the simulator
// (the seam through which product code reaches simulation, set by DonServer; no casts), and
// the object library the trials load the clicked object from.
//
// Thread-safe (an internal mutex guards the library); the functions that take the robot
// mutate its world, so the caller must hold the robot (RobotOwner lease).

#include <cstdint>
#include <mutex>
#include <optional>

#include "absl/status/statusor.h"
#include "core/grasp/sim_trial.h"
#include "core/robot/sim_robot.h"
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

  /// The trial that places `clicked`'s object alone (`seed`, `deformation` in [0, 1]).
  /// INVALID_ARGUMENT naming `simulated_trial.deformation`; the library's errors.
  absl::StatusOr<grasp::TrialSetup> Setup(const grasp::ClickedPoint& clicked, uint32_t seed,
                                          double deformation);

 private:
  robot::SimRobot* robot_;
  std::mutex mutex_;
  std::optional<sim::ObjectLibrary> library_;  // created on first use
};

/// `request`'s deformation checked as core checks it (grasp::ValidateTrialSetup), the message
/// naming the request's field.
absl::Status CheckSimulatedTrialDeformation(double deformation);

}  // namespace don::server
