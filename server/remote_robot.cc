#include "server/remote_robot.h"

#include <cmath>

#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"
#include "core/common/status_macros.h"
#include "grpcpp/grpcpp.h"
#include "server/log.h"
#include "server/proto_convert.h"
#include "server/scene_import.h"
#include "server/status_mapping.h"

namespace don::server {
namespace {

/// A client context whose deadline is `timeout` from now.
std::unique_ptr<grpc::ClientContext> ContextWithin(std::chrono::milliseconds timeout) {
  auto context = std::make_unique<grpc::ClientContext>();
  context->set_deadline(std::chrono::system_clock::now() + timeout);
  return context;
}

/// A bridge response that breaks the protocol: INTERNAL naming the call and field.
absl::Status Malformed(const std::string& address, const char* method,
                       const absl::Status& problem) {
  return absl::InternalError(absl::StrCat("robot bridge at ", address, " sent a malformed ",
                                          method, " response: ", problem.message()));
}

Eigen::Vector3d VectorFromProto(const v1::Vector3& v) { return {v.x(), v.y(), v.z()}; }

/// The wire carries rotations as unit quaternions, which would silently "repair" a matrix that
/// is not a rotation: such a pose is refused here, before anything is sent.
absl::Status CheckRigid(const geometry::RigidTransform& X, const char* name) {
  if (!X.translation().allFinite() || !X.linear().allFinite() ||
      (X.linear().transpose() * X.linear() - Eigen::Matrix3d::Identity()).norm() > 1e-6 ||
      X.linear().determinant() < 0) {
    return absl::InvalidArgumentError(absl::StrCat(name, " is not a finite rigid transform"));
  }
  return absl::OkStatus();
}

}  // namespace

absl::StatusOr<std::unique_ptr<RemoteRobot>> RemoteRobot::Create(
    const RemoteRobotOptions& options) {
  if (options.address.empty()) {
    return absl::InvalidArgumentError("robot bridge address is empty; give HOST:PORT");
  }
  for (const auto& [name, timeout] :
       std::initializer_list<std::pair<const char*, std::chrono::milliseconds>>{
           {"connect_timeout", options.connect_timeout},
           {"status_timeout", options.status_timeout},
           {"motion_timeout", options.motion_timeout},
           {"capture_timeout", options.capture_timeout},
           {"gripper_timeout", options.gripper_timeout},
           {"grasp_timeout", options.grasp_timeout},
           {"estop_timeout", options.estop_timeout}}) {
    if (timeout.count() <= 0) {
      return absl::InvalidArgumentError(
          absl::StrFormat("%s is %d ms; it must be > 0", name, timeout.count()));
    }
  }
  grpc::ChannelArguments arguments;
  arguments.SetMaxReceiveMessageSize(options.max_receive_message_bytes);
  // Reconnect quickly after a bridge restart (gRPC's default backoff grows to 120 s).
  arguments.SetInt(GRPC_ARG_INITIAL_RECONNECT_BACKOFF_MS, 100);
  arguments.SetInt(GRPC_ARG_MIN_RECONNECT_BACKOFF_MS, 100);
  arguments.SetInt(GRPC_ARG_MAX_RECONNECT_BACKOFF_MS, 1000);
  std::shared_ptr<grpc::Channel> channel = grpc::CreateCustomChannel(
      options.address, grpc::InsecureChannelCredentials(), arguments);

  // Wait for the bridge to come up (up to connect_timeout), then ask what it is.
  auto context = ContextWithin(options.connect_timeout);
  context->set_wait_for_ready(true);
  auto stub = v1::RobotBridge::NewStub(channel);
  v1::BridgeInfo info;
  const grpc::Status got = stub->GetInfo(context.get(), v1::GetBridgeInfoRequest(), &info);
  if (!got.ok()) {
    if (got.error_code() == grpc::StatusCode::DEADLINE_EXCEEDED ||
        got.error_code() == grpc::StatusCode::UNAVAILABLE) {
      return absl::UnavailableError(absl::StrFormat(
          "robot bridge at %s did not answer GetInfo within %d ms (is the bridge running?): %s",
          options.address, options.connect_timeout.count(), got.error_message()));
    }
    return absl::Status(FromGrpcStatus(got).code(),
                        absl::StrCat("robot bridge at ", options.address,
                                     ": GetInfo: ", got.error_message()));
  }
  absl::StatusOr<geometry::PinholeCamera> camera = CameraFromProto(info.camera(), "camera");
  if (!camera.ok()) return Malformed(options.address, "GetInfo", camera.status());
  if (!info.has_workspace_centre_w()) {
    return Malformed(options.address, "GetInfo",
                     absl::InvalidArgumentError("workspace_centre_W is required"));
  }
  const Eigen::Vector3d centre_W = VectorFromProto(info.workspace_centre_w());
  if (!centre_W.allFinite()) {
    return Malformed(options.address, "GetInfo",
                     absl::InvalidArgumentError("workspace_centre_W is not finite"));
  }
  std::unique_ptr<RemoteRobot> robot(new RemoteRobot(options, std::move(channel), *camera));
  robot->robot_name_ = info.robot_name();
  robot->workspace_centre_W_ = centre_W;
  return robot;
}

absl::Status RemoteRobot::CheckNotStopped() const {
  if (estopped_.load()) {
    return absl::FailedPreconditionError(
        "robot is e-stopped (latched by the server); call Reset() first");
  }
  return absl::OkStatus();
}

absl::Status RemoteRobot::FromBridge(const grpc::Status& status, const char* method,
                                     std::chrono::milliseconds timeout) const {
  if (status.ok()) return absl::OkStatus();
  const std::string& address = options_.address;
  switch (status.error_code()) {
    case grpc::StatusCode::UNAVAILABLE:
      return absl::UnavailableError(
          absl::StrCat("robot bridge at ", address, " is unavailable (", method,
                       "): ", status.error_message()));
    case grpc::StatusCode::DEADLINE_EXCEEDED:
      return absl::DeadlineExceededError(absl::StrFormat(
          "robot bridge at %s did not finish %s within %d ms", address, method, timeout.count()));
    case grpc::StatusCode::INVALID_ARGUMENT:
    case grpc::StatusCode::FAILED_PRECONDITION:
    case grpc::StatusCode::ABORTED:
    case grpc::StatusCode::OUT_OF_RANGE:
    case grpc::StatusCode::NOT_FOUND:
      // The robot's own answer: it already names the problem.
      return FromGrpcStatus(status);
    default:
      return absl::Status(FromGrpcStatus(status).code(),
                          absl::StrCat("robot bridge at ", address, ": ", method, ": ",
                                       status.error_message()));
  }
}

absl::StatusOr<robot::RobotStatus> RemoteRobot::StatusFromProto(const v1::BridgeStatus& status,
                                                                const char* method) const {
  robot::RobotStatus result;
  result.backend = absl::StrCat("bridge:", options_.address);
  result.estopped = status.estopped() || estopped_.load();
  result.gripper_closed = status.gripper_closed();
  absl::StatusOr<geometry::RigidTransform> X_WE =
      PoseFromProto(status.has_x_we() ? &status.x_we() : nullptr, "X_WE");
  if (!X_WE.ok()) return Malformed(options_.address, method, X_WE.status());
  absl::StatusOr<geometry::RigidTransform> X_EC =
      PoseFromProto(status.has_x_ec() ? &status.x_ec() : nullptr, "X_EC");
  if (!X_EC.ok()) return Malformed(options_.address, method, X_EC.status());
  result.X_WE = *X_WE;
  result.X_EC = *X_EC;
  return result;
}

absl::StatusOr<robot::RobotStatus> RemoteRobot::Status() const {
  auto context = ContextWithin(options_.status_timeout);
  v1::BridgeStatus response;
  DON_RETURN_IF_ERROR(FromBridge(
      stub_->GetStatus(context.get(), v1::GetBridgeStatusRequest(), &response), "GetStatus",
      options_.status_timeout));
  return StatusFromProto(response, "GetStatus");
}

absl::Status RemoteRobot::MoveEndEffector(const geometry::RigidTransform& X_WE) {
  DON_RETURN_IF_ERROR(CheckNotStopped());
  DON_RETURN_IF_ERROR(CheckRigid(X_WE, "X_WE"));
  v1::BridgeMoveEndEffectorRequest request;
  PoseToProto(X_WE, request.mutable_x_we());
  auto context = ContextWithin(options_.motion_timeout);
  v1::BridgeStatus response;
  return FromBridge(stub_->MoveEndEffector(context.get(), request, &response), "MoveEndEffector",
                    options_.motion_timeout);
}

absl::Status RemoteRobot::MoveCamera(const geometry::RigidTransform& X_WC) {
  DON_RETURN_IF_ERROR(CheckNotStopped());
  DON_RETURN_IF_ERROR(CheckRigid(X_WC, "X_WC"));
  v1::BridgeMoveCameraRequest request;
  PoseToProto(X_WC, request.mutable_x_wc());
  auto context = ContextWithin(options_.motion_timeout);
  v1::BridgeStatus response;
  return FromBridge(stub_->MoveCamera(context.get(), request, &response), "MoveCamera",
                    options_.motion_timeout);
}

absl::StatusOr<robot::RgbdFrame> RemoteRobot::Capture() {
  DON_RETURN_IF_ERROR(CheckNotStopped());
  auto context = ContextWithin(options_.capture_timeout);
  v1::BridgeCaptureResponse response;
  DON_RETURN_IF_ERROR(
      FromBridge(stub_->Capture(context.get(), v1::BridgeCaptureRequest(), &response), "Capture",
                 options_.capture_timeout));
  robot::RgbdFrame frame;
  absl::StatusOr<cv::Mat> rgb =
      DecodeRgb(response.rgb(), camera_.width(), camera_.height(), "rgb");
  if (!rgb.ok()) return Malformed(options_.address, "Capture", rgb.status());
  absl::StatusOr<cv::Mat> depth =
      DecodeDepth(response.depth(), camera_.width(), camera_.height(), "depth");
  if (!depth.ok()) return Malformed(options_.address, "Capture", depth.status());
  absl::StatusOr<geometry::RigidTransform> X_WC =
      PoseFromProto(response.has_x_wc() ? &response.x_wc() : nullptr, "X_WC");
  if (!X_WC.ok()) return Malformed(options_.address, "Capture", X_WC.status());
  frame.rgb = *std::move(rgb);
  frame.depth_mm = *std::move(depth);
  frame.X_WC = *X_WC;
  frame.timestamp_ns = response.timestamp_ns();
  return frame;
}

absl::Status RemoteRobot::SetGripper(bool closed) {
  DON_RETURN_IF_ERROR(CheckNotStopped());
  v1::BridgeSetGripperRequest request;
  request.set_closed(closed);
  auto context = ContextWithin(options_.gripper_timeout);
  v1::BridgeStatus response;
  return FromBridge(stub_->SetGripper(context.get(), request, &response), "SetGripper",
                    options_.gripper_timeout);
}

absl::StatusOr<robot::GraspOutcome> RemoteRobot::ExecuteGrasp(
    const geometry::RigidTransform& X_WG, double approach_m, double opening_m) {
  DON_RETURN_IF_ERROR(CheckNotStopped());
  DON_RETURN_IF_ERROR(CheckRigid(X_WG, "X_WG"));
  v1::BridgeExecuteGraspRequest request;
  PoseToProto(X_WG, request.mutable_x_wg());
  request.set_approach_m(approach_m);
  request.set_opening_m(opening_m);
  auto context = ContextWithin(options_.grasp_timeout);
  v1::BridgeGraspOutcome response;
  DON_RETURN_IF_ERROR(FromBridge(stub_->ExecuteGrasp(context.get(), request, &response),
                                 "ExecuteGrasp", options_.grasp_timeout));
  robot::GraspOutcome outcome;
  outcome.contact = response.contact();
  outcome.held = response.held();
  outcome.object_instance_id = response.object_instance_id();
  outcome.object_name = response.object_name();
  outcome.contact_midpoint_W = VectorFromProto(response.contact_midpoint_w());
  outcome.contact_midpoint_O = VectorFromProto(response.contact_midpoint_o());
  outcome.width_m = response.width_m();
  outcome.detail = response.detail();
  return outcome;
}

absl::Status RemoteRobot::SetHandEyeExtrinsics(const geometry::RigidTransform& X_EC) {
  // Allowed while e-stopped (no motion).
  DON_RETURN_IF_ERROR(CheckRigid(X_EC, "X_EC"));
  v1::BridgeSetHandEyeExtrinsicsRequest request;
  PoseToProto(X_EC, request.mutable_x_ec());
  auto context = ContextWithin(options_.status_timeout);
  v1::BridgeStatus response;
  return FromBridge(stub_->SetHandEyeExtrinsics(context.get(), request, &response),
                    "SetHandEyeExtrinsics", options_.status_timeout);
}

void RemoteRobot::EStop() {
  estopped_.store(true);  // first: from here on no motion leaves this process
  auto context = ContextWithin(options_.estop_timeout);
  v1::BridgeStatus response;
  const grpc::Status sent = stub_->EStop(context.get(), v1::BridgeEStopRequest(), &response);
  if (!sent.ok()) {
    LogEvent("robot_bridge_estop_not_delivered",
             {{"bridge", options_.address},
              {"error", FromBridge(sent, "EStop", options_.estop_timeout).ToString()}},
             LogLevel::kError);
  }
}

absl::Status RemoteRobot::Reset() {
  auto context = ContextWithin(options_.gripper_timeout);
  v1::BridgeStatus response;
  DON_RETURN_IF_ERROR(FromBridge(stub_->Reset(context.get(), v1::BridgeResetRequest(), &response),
                                 "Reset", options_.gripper_timeout));
  estopped_.store(false);  // only once the robot itself has been reset
  return absl::OkStatus();
}

}  // namespace don::server
