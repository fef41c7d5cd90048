#pragma once
// don.v1.RobotBridge served over any robot::Robot: the reference implementation of the bridge
// protocol (proto/don/v1/robot_bridge.proto). `don_robot_bridge` serves the simulated robot
// with it; a lab whose driver is C++ can implement robot::Robot and serve it the same way.
//
// Handlers translate and delegate (no logic): requests are checked at the boundary
// (INVALID_ARGUMENT naming the field), then the robot's status goes back as the call's status.
// EStop goes straight to Robot::EStop and never waits for a motion in progress.
//
// Thread-safe if the robot is (robot::Robot requires it).

#include <string>

#include "Eigen/Core"
#include "core/robot/robot.h"
#include "proto/don/v1/robot_bridge.grpc.pb.h"

namespace don::server {

class RobotBridgeServiceImpl : public v1::RobotBridge::Service {
 public:
  /// `robot` must outlive the service. `robot_name` and `workspace_centre_W` (metres, in W) are
  /// what GetInfo reports.
  RobotBridgeServiceImpl(robot::Robot* robot, std::string robot_name,
                         const Eigen::Vector3d& workspace_centre_W)
      : robot_(robot), robot_name_(std::move(robot_name)),
        workspace_centre_W_(workspace_centre_W) {}

  grpc::Status GetInfo(grpc::ServerContext*, const v1::GetBridgeInfoRequest*,
                       v1::BridgeInfo* response) override;
  grpc::Status GetStatus(grpc::ServerContext*, const v1::GetBridgeStatusRequest*,
                         v1::BridgeStatus* response) override;
  grpc::Status MoveEndEffector(grpc::ServerContext*,
                               const v1::BridgeMoveEndEffectorRequest* request,
                               v1::BridgeStatus* response) override;
  grpc::Status MoveCamera(grpc::ServerContext*, const v1::BridgeMoveCameraRequest* request,
                          v1::BridgeStatus* response) override;
  grpc::Status Capture(grpc::ServerContext*, const v1::BridgeCaptureRequest*,
                       v1::BridgeCaptureResponse* response) override;
  grpc::Status SetGripper(grpc::ServerContext*, const v1::BridgeSetGripperRequest* request,
                          v1::BridgeStatus* response) override;
  grpc::Status ExecuteGrasp(grpc::ServerContext*, const v1::BridgeExecuteGraspRequest* request,
                            v1::BridgeGraspOutcome* response) override;
  grpc::Status SetHandEyeExtrinsics(grpc::ServerContext*,
                                    const v1::BridgeSetHandEyeExtrinsicsRequest* request,
                                    v1::BridgeStatus* response) override;
  grpc::Status EStop(grpc::ServerContext*, const v1::BridgeEStopRequest*,
                     v1::BridgeStatus* response) override;
  grpc::Status Reset(grpc::ServerContext*, const v1::BridgeResetRequest*,
                     v1::BridgeStatus* response) override;

 private:
  grpc::Status FillStatus(v1::BridgeStatus* response) const;

  robot::Robot* robot_;
  std::string robot_name_;
  Eigen::Vector3d workspace_centre_W_;
};

}  // namespace don::server
