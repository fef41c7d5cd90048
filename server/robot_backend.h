#pragma once
// Robot backends the server can drive, chosen with --robot:
//   sim                 the in-process simulated robot (default; robot::SimRobot over an empty
//                       table; CollectScenes jobs place objects)
//   bridge:HOST:PORT    a remote robot behind a RobotBridge gRPC server (RemoteRobot; see
//                       proto/don/v1/robot_bridge.proto), e.g. a real arm's driver or
//                       don_robot_bridge serving the simulator in another process
//
// MakeSimRobot is the one place the simulated robot is built: don_server's sim backend and
// don_robot_bridge use it alike.

#include <cstdint>
#include <memory>
#include <optional>
#include <string>
#include <vector>

#include "absl/status/statusor.h"
#include "core/sim_robot/sim_robot.h"
#include "core/sim/object_library.h"

namespace don::server {

struct RobotBackendSpec {
  enum class Kind { kSim, kBridge };
  Kind kind = Kind::kSim;
  std::string bridge_address;  ///< HOST:PORT for kBridge
};

/// Parses a --robot value. INVALID_ARGUMENT naming the value for anything else than "sim" or
/// "bridge:HOST:PORT" (HOST non-empty, PORT 1..65535).
absl::StatusOr<RobotBackendSpec> ParseRobotBackend(const std::string& value);

struct SimRobotBackendOptions {
  /// Scale of the camera's images (1 = 640x480; tests use 0.25), in (0, 1].
  double camera_scale = 1.0;
  /// Seeds the depth noise (and the placement of `objects`).
  uint32_t seed = 1;
  /// Object library names placed on the table at random (seeded) before the robot starts;
  /// empty: an empty table. don_server leaves it empty (its CollectScenes jobs place objects);
  /// don_robot_bridge places these so that the bridge's camera sees something.
  std::vector<std::string> objects;
  /// Deformation of the placed objects, 0 (rigid) .. 1.
  double deformation = 0.0;
  /// Where the camera is physically mounted when it is off the nominal extrinsics (a wrist
  /// camera to calibrate; robot::SimRobotOptions::true_X_EC). Unset: on the nominal mount.
  std::optional<geometry::RigidTransform> true_X_EC;
};

/// The simulated robot over a committed (renderable) world. INVALID_ARGUMENT for a camera scale
/// outside (0, 1], a deformation outside [0, 1] or an object name not in `library` (required
/// when `objects` is not empty).
absl::StatusOr<std::unique_ptr<robot::SimRobot>> MakeSimRobot(
    const SimRobotBackendOptions& options, const sim::ObjectLibrary* library = nullptr);

}  // namespace don::server
