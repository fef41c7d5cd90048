#pragma once
// don.v1.RobotService: interactive robot calls. Motion, capture, gripper and reset take the robot
// through RobotOwner::TryAcquire (ABORTED while busy); EStop goes straight to the robot.

#include "proto/don/v1/robot.grpc.pb.h"
#include "server/robot_owner.h"

namespace don::server {

class RobotServiceImpl final : public v1::RobotService::Service {
 public:
  explicit RobotServiceImpl(RobotOwner* owner) : owner_(owner) {}

  grpc::Status GetStatus(grpc::ServerContext*, const v1::GetRobotStatusRequest*,
                         v1::RobotStatus* response) override;
  grpc::Status MoveEndEffector(grpc::ServerContext*, const v1::MoveEndEffectorRequest* request,
                               v1::RobotStatus* response) override;
  grpc::Status MoveCamera(grpc::ServerContext*, const v1::MoveCameraRequest* request,
                          v1::RobotStatus* response) override;
  grpc::Status Capture(grpc::ServerContext*, const v1::CaptureRequest*,
                       v1::CaptureResponse* response) override;
  grpc::Status SetGripper(grpc::ServerContext*, const v1::SetGripperRequest* request,
                          v1::RobotStatus* response) override;
  grpc::Status EStop(grpc::ServerContext*, const v1::EStopRequest*,
                     v1::RobotStatus* response) override;
  grpc::Status Reset(grpc::ServerContext*, const v1::ResetRequest*,
                     v1::RobotStatus* response) override;

 private:
  absl::Status FillStatus(v1::RobotStatus* response) const;

  RobotOwner* owner_;
};

}  // namespace don::server
