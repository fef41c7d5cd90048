#include "server/robot_service.h"

#include "absl/strings/str_cat.h"
#include "core/common/status_macros.h"
#include "server/log.h"
#include "server/proto_convert.h"
#include "server/status_mapping.h"

namespace don::server {
namespace {

constexpr char kInteractive[] = "interactive";

/// Prefixes the robot's INVALID_ARGUMENT (e.g. out of reach) with the request field it concerns.
absl::Status NameField(const absl::Status& status, const std::string& field) {
  if (status.code() != absl::StatusCode::kInvalidArgument) return status;
  return absl::InvalidArgumentError(absl::StrCat(field, ": ", status.message()));
}

}  // namespace

absl::Status RobotServiceImpl::FillStatus(v1::RobotStatus* response) const {
  DON_ASSIGN_OR_RETURN(robot::RobotStatus status, owner_->robot().Status());
  response->set_backend(status.backend);
  response->set_estopped(status.estopped);
  response->set_gripper_closed(status.gripper_closed);
  PoseToProto(status.X_WE, response->mutable_x_we());
  PoseToProto(status.X_EC, response->mutable_x_ec());
  PoseToProto(status.X_WE * status.X_EC, response->mutable_x_wc());
  response->set_busy_with(owner_->holder());
  CameraToProto(owner_->robot().camera(), response->mutable_camera());
  return absl::OkStatus();
}

grpc::Status RobotServiceImpl::GetStatus(grpc::ServerContext*, const v1::GetRobotStatusRequest*,
                                         v1::RobotStatus* response) {
  return ToGrpcStatus(FillStatus(response));
}

grpc::Status RobotServiceImpl::MoveEndEffector(grpc::ServerContext*,
                                               const v1::MoveEndEffectorRequest* request,
                                               v1::RobotStatus* response) {
  absl::StatusOr<geometry::RigidTransform> X_WE =
      PoseFromProto(request->has_x_we() ? &request->x_we() : nullptr, "X_WE");
  if (!X_WE.ok()) return ToGrpcStatus(X_WE.status());
  absl::StatusOr<RobotOwner::Lease> lease = owner_->TryAcquire(kInteractive);
  if (!lease.ok()) return ToGrpcStatus(lease.status());
  absl::Status moved = NameField(lease->robot().MoveEndEffector(*X_WE), "X_WE");
  if (!moved.ok()) return ToGrpcStatus(moved);
  return ToGrpcStatus(FillStatus(response));
}

grpc::Status RobotServiceImpl::MoveCamera(grpc::ServerContext*,
                                          const v1::MoveCameraRequest* request,
                                          v1::RobotStatus* response) {
  absl::StatusOr<geometry::RigidTransform> X_WC =
      PoseFromProto(request->has_x_wc() ? &request->x_wc() : nullptr, "X_WC");
  if (!X_WC.ok()) return ToGrpcStatus(X_WC.status());
  absl::StatusOr<RobotOwner::Lease> lease = owner_->TryAcquire(kInteractive);
  if (!lease.ok()) return ToGrpcStatus(lease.status());
  absl::Status moved = NameField(lease->robot().MoveCamera(*X_WC), "X_WC");
  if (!moved.ok()) return ToGrpcStatus(moved);
  return ToGrpcStatus(FillStatus(response));
}

grpc::Status RobotServiceImpl::Capture(grpc::ServerContext*, const v1::CaptureRequest*,
                                       v1::CaptureResponse* response) {
  absl::StatusOr<RobotOwner::Lease> lease = owner_->TryAcquire(kInteractive);
  if (!lease.ok()) return ToGrpcStatus(lease.status());
  absl::StatusOr<robot::RgbdFrame> frame = lease->robot().Capture();
  if (!frame.ok()) return ToGrpcStatus(frame.status());
  absl::Status status = ImageToProto(frame->rgb, response->mutable_rgb());
  if (status.ok()) status = ImageToProto(frame->depth_mm, response->mutable_depth());
  if (!status.ok()) return ToGrpcStatus(absl::InternalError(status.message()));
  PoseToProto(frame->X_WC, response->mutable_x_wc());
  response->set_timestamp_ns(frame->timestamp_ns);
  CameraToProto(lease->robot().camera(), response->mutable_camera());
  return grpc::Status::OK;
}

grpc::Status RobotServiceImpl::SetGripper(grpc::ServerContext*,
                                          const v1::SetGripperRequest* request,
                                          v1::RobotStatus* response) {
  absl::StatusOr<RobotOwner::Lease> lease = owner_->TryAcquire(kInteractive);
  if (!lease.ok()) return ToGrpcStatus(lease.status());
  absl::Status status = lease->robot().SetGripper(request->closed());
  if (!status.ok()) return ToGrpcStatus(status);
  return ToGrpcStatus(FillStatus(response));
}

grpc::Status RobotServiceImpl::EStop(grpc::ServerContext* context, const v1::EStopRequest*,
                                     v1::RobotStatus* response) {
  owner_->EStop();  // first, before anything that could fail or wait
  LogEvent("robot_estop",
           {{"peer", context ? context->peer() : ""}, {"busy_with", owner_->holder()}},
           LogLevel::kWarning);
  return ToGrpcStatus(FillStatus(response));
}

grpc::Status RobotServiceImpl::Reset(grpc::ServerContext*, const v1::ResetRequest*,
                                     v1::RobotStatus* response) {
  absl::StatusOr<RobotOwner::Lease> lease = owner_->TryAcquire(kInteractive);
  if (!lease.ok()) return ToGrpcStatus(lease.status());
  absl::Status status = lease->robot().Reset();
  if (!status.ok()) return ToGrpcStatus(status);
  LogEvent("robot_reset", {});
  return ToGrpcStatus(FillStatus(response));
}

}  // namespace don::server
