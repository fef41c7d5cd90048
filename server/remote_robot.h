#pragma once
// RemoteRobot: a robot::Robot whose arm, camera and gripper live behind a RobotBridge gRPC
// server (proto/don/v1/robot_bridge.proto) that a real robot's driver implements. The server
// drives it exactly like the simulated robot (don_server --robot=bridge:HOST:PORT).
//
// Every call is one RPC with a deadline (RemoteRobotOptions). gRPC status codes come back as
// the absl codes of the same meaning. A bridge that cannot be reached is UNAVAILABLE and a call
// past its deadline DEADLINE_EXCEEDED, both with a message naming the bridge address and the
// call; the bridge's own errors (INVALID_ARGUMENT for a pose out of reach, FAILED_PRECONDITION
// while e-stopped, ...) keep their code and message. A malformed response (an image of the
// wrong size, a non-unit quaternion) is INTERNAL naming the field.
//
// E-stop: EStop() latches a local flag first, then tells the bridge with a short deadline
// (`estop_timeout`, 0.5 s by default) and never waits longer; a failure to reach the bridge is
// logged. While the local latch is set, motion, capture, gripper and grasp calls fail with
// FAILED_PRECONDITION without calling the bridge, even when it is unreachable; Status()
// reports estopped. Reset() clears the local latch only after the bridge's Reset succeeded.
//
// Frames and units as robot::Robot. camera() and workspace_centre_W() are read once from the
// bridge's GetInfo when connecting. Thread-safe (gRPC stubs are; the latch is atomic).

#include <atomic>
#include <chrono>
#include <memory>
#include <string>

#include "Eigen/Core"
#include "core/robot/robot.h"
#include "grpcpp/channel.h"
#include "proto/don/v1/robot_bridge.grpc.pb.h"

namespace don::server {

struct RemoteRobotOptions {
  /// The bridge, host:port (e.g. "127.0.0.1:50061" or "robot-pc.lab:50061").
  std::string address;
  /// How long Create waits for the bridge to answer GetInfo.
  std::chrono::milliseconds connect_timeout{5000};
  /// Per-call deadlines.
  std::chrono::milliseconds status_timeout{5000};  ///< GetStatus, SetHandEyeExtrinsics
  std::chrono::milliseconds motion_timeout{60000};  ///< MoveEndEffector, MoveCamera
  std::chrono::milliseconds capture_timeout{30000};
  std::chrono::milliseconds gripper_timeout{30000};  ///< SetGripper, Reset
  std::chrono::milliseconds grasp_timeout{120000};
  std::chrono::milliseconds estop_timeout{500};
  /// Largest response accepted (a capture is ~1.5 MB at 640x480).
  int max_receive_message_bytes = 64 << 20;
};

class RemoteRobot : public robot::Robot {
 public:
  /// Connects and reads the bridge's GetInfo. INVALID_ARGUMENT for an empty address or
  /// non-positive timeouts; UNAVAILABLE naming the address if the bridge does not answer within
  /// connect_timeout; INTERNAL if its info is malformed (bad intrinsics, no workspace centre).
  static absl::StatusOr<std::unique_ptr<RemoteRobot>> Create(const RemoteRobotOptions& options);

  /// Status of the bridged robot; backend is "bridge:<address>", estopped includes the local
  /// latch.
  absl::StatusOr<robot::RobotStatus> Status() const override;
  geometry::PinholeCamera camera() const override { return camera_; }
  absl::Status MoveEndEffector(const geometry::RigidTransform& X_WE) override;
  absl::Status MoveCamera(const geometry::RigidTransform& X_WC) override;
  absl::StatusOr<robot::RgbdFrame> Capture() override;
  absl::Status SetGripper(bool closed) override;
  absl::StatusOr<robot::GraspOutcome> ExecuteGrasp(const geometry::RigidTransform& X_WG,
                                                   double approach_m,
                                                   double opening_m) override;
  absl::Status SetHandEyeExtrinsics(const geometry::RigidTransform& X_EC) override;
  void EStop() override;
  absl::Status Reset() override;

  /// What the bridge reported in GetInfo.
  const std::string& robot_name() const { return robot_name_; }
  /// The workspace (table) centre in W, metres.
  const Eigen::Vector3d& workspace_centre_W() const { return workspace_centre_W_; }
  const std::string& address() const { return options_.address; }

 private:
  RemoteRobot(const RemoteRobotOptions& options, std::shared_ptr<grpc::Channel> channel,
              const geometry::PinholeCamera& camera)
      : options_(options), channel_(std::move(channel)),
        stub_(v1::RobotBridge::NewStub(channel_)), camera_(camera) {}
  /// FAILED_PRECONDITION while the local latch is set.
  absl::Status CheckNotStopped() const;
  /// The call's gRPC status as an absl status (see the class comment).
  absl::Status FromBridge(const grpc::Status& status, const char* method,
                          std::chrono::milliseconds timeout) const;
  absl::StatusOr<robot::RobotStatus> StatusFromProto(const v1::BridgeStatus& status,
                                                     const char* method) const;

  RemoteRobotOptions options_;
  std::shared_ptr<grpc::Channel> channel_;
  std::unique_ptr<v1::RobotBridge::Stub> stub_;
  geometry::PinholeCamera camera_;
  std::string robot_name_;
  Eigen::Vector3d workspace_centre_W_ = Eigen::Vector3d::Zero();
  std::atomic<bool> estopped_{false};
};

}  // namespace don::server
