#include "server/robot_bridge_service.h"

#include <cmath>

#include "absl/strings/str_format.h"
#include "server/proto_convert.h"
#include "server/status_mapping.h"

namespace don::server {
namespace {

void VectorToProto(const Eigen::Vector3d& p, v1::Vector3* proto) {
  proto->set_x(p.x());
  proto->set_y(p.y());
  proto->set_z(p.z());
}

}  // namespace

grpc::Status RobotBridgeServiceImpl::FillStatus(v1::BridgeStatus* response) const {
  absl::StatusOr<robot::RobotStatus> status = robot_->Status();
  if (!status.ok()) return ToGrpcStatus(status.status());
  response->set_estopped(status->estopped);
  response->set_gripper_closed(status->gripper_closed);
  PoseToProto(status->X_WE, response->mutable_x_we());
  PoseToProto(status->X_EC, response->mutable_x_ec());
  return grpc::Status::OK;
}

grpc::Status RobotBridgeServiceImpl::GetInfo(grpc::ServerContext*, const v1::GetBridgeInfoRequest*,
                                             v1::BridgeInfo* response) {
  response->set_robot_name(robot_name_);
  CameraToProto(robot_->camera(), response->mutable_camera());
  VectorToProto(workspace_centre_W_, response->mutable_workspace_centre_w());
  return grpc::Status::OK;
}

grpc::Status RobotBridgeServiceImpl::GetStatus(grpc::ServerContext*,
                                               const v1::GetBridgeStatusRequest*,
                                               v1::BridgeStatus* response) {
  return FillStatus(response);
}

grpc::Status RobotBridgeServiceImpl::MoveEndEffector(
    grpc::ServerContext*, const v1::BridgeMoveEndEffectorRequest* request,
    v1::BridgeStatus* response) {
  absl::StatusOr<geometry::RigidTransform> X_WE =
      PoseFromProto(request->has_x_we() ? &request->x_we() : nullptr, "X_WE");
  if (!X_WE.ok()) return ToGrpcStatus(X_WE.status());
  if (absl::Status moved = robot_->MoveEndEffector(*X_WE); !moved.ok()) {
    return ToGrpcStatus(moved);
  }
  return FillStatus(response);
}

grpc::Status RobotBridgeServiceImpl::MoveCamera(grpc::ServerContext*,
                                                const v1::BridgeMoveCameraRequest* request,
                                                v1::BridgeStatus* response) {
  absl::StatusOr<geometry::RigidTransform> X_WC =
      PoseFromProto(request->has_x_wc() ? &request->x_wc() : nullptr, "X_WC");
  if (!X_WC.ok()) return ToGrpcStatus(X_WC.status());
  if (absl::Status moved = robot_->MoveCamera(*X_WC); !moved.ok()) return ToGrpcStatus(moved);
  return FillStatus(response);
}

grpc::Status RobotBridgeServiceImpl::Capture(grpc::ServerContext*, const v1::BridgeCaptureRequest*,
                                             v1::BridgeCaptureResponse* response) {
  absl::StatusOr<robot::RgbdFrame> frame = robot_->Capture();
  if (!frame.ok()) return ToGrpcStatus(frame.status());
  absl::Status status = ImageToProto(frame->rgb, response->mutable_rgb());
  if (status.ok()) status = ImageToProto(frame->depth_mm, response->mutable_depth());
  if (!status.ok()) return ToGrpcStatus(absl::InternalError(status.message()));
  PoseToProto(frame->X_WC, response->mutable_x_wc());
  response->set_timestamp_ns(frame->timestamp_ns);
  return grpc::Status::OK;
}

grpc::Status RobotBridgeServiceImpl::SetGripper(grpc::ServerContext*,
                                                const v1::BridgeSetGripperRequest* request,
                                                v1::BridgeStatus* response) {
  if (absl::Status set = robot_->SetGripper(request->closed()); !set.ok()) {
    return ToGrpcStatus(set);
  }
  return FillStatus(response);
}

grpc::Status RobotBridgeServiceImpl::ExecuteGrasp(grpc::ServerContext*,
                                                  const v1::BridgeExecuteGraspRequest* request,
                                                  v1::BridgeGraspOutcome* response) {
  absl::StatusOr<geometry::RigidTransform> X_WG =
      PoseFromProto(request->has_x_wg() ? &request->x_wg() : nullptr, "X_WG");
  if (!X_WG.ok()) return ToGrpcStatus(X_WG.status());
  if (!(std::isfinite(request->approach_m()) && request->approach_m() >= 0)) {
    return ToGrpcStatus(absl::InvalidArgumentError(
        absl::StrFormat("approach_m is %g; it must be a distance >= 0 (metres)",
                        request->approach_m())));
  }
  if (!std::isfinite(request->opening_m())) {
    return ToGrpcStatus(absl::InvalidArgumentError(
        "opening_m is not finite; it must be the finger opening in metres (0: fully open)"));
  }
  absl::StatusOr<robot::GraspOutcome> outcome =
      robot_->ExecuteGrasp(*X_WG, request->approach_m(), request->opening_m());
  if (!outcome.ok()) return ToGrpcStatus(outcome.status());
  response->set_contact(outcome->contact);
  response->set_held(outcome->held);
  response->set_object_instance_id(outcome->object_instance_id);
  response->set_object_name(outcome->object_name);
  VectorToProto(outcome->contact_midpoint_W, response->mutable_contact_midpoint_w());
  VectorToProto(outcome->contact_midpoint_O, response->mutable_contact_midpoint_o());
  response->set_width_m(outcome->width_m);
  response->set_detail(outcome->detail);
  return grpc::Status::OK;
}

grpc::Status RobotBridgeServiceImpl::SetHandEyeExtrinsics(
    grpc::ServerContext*, const v1::BridgeSetHandEyeExtrinsicsRequest* request,
    v1::BridgeStatus* response) {
  absl::StatusOr<geometry::RigidTransform> X_EC =
      PoseFromProto(request->has_x_ec() ? &request->x_ec() : nullptr, "X_EC");
  if (!X_EC.ok()) return ToGrpcStatus(X_EC.status());
  if (absl::Status set = robot_->SetHandEyeExtrinsics(*X_EC); !set.ok()) {
    return ToGrpcStatus(set);
  }
  return FillStatus(response);
}

grpc::Status RobotBridgeServiceImpl::EStop(grpc::ServerContext*, const v1::BridgeEStopRequest*,
                                           v1::BridgeStatus* response) {
  robot_->EStop();  // first, before anything that could fail or wait
  return FillStatus(response);
}

grpc::Status RobotBridgeServiceImpl::Reset(grpc::ServerContext*, const v1::BridgeResetRequest*,
                                           v1::BridgeStatus* response) {
  if (absl::Status reset = robot_->Reset(); !reset.ok()) return ToGrpcStatus(reset);
  return FillStatus(response);
}

}  // namespace don::server
