// donctl robot status | estop | reset | capture | gripper | move | calibrate | calibration.

#include <filesystem>

#include "absl/strings/numbers.h"
#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"
#include "absl/strings/str_split.h"
#include "client/context.h"
#include "client/images.h"
#include "client/jobs_common.h"
#include "client/output.h"
#include "proto/don/v1/calibration.grpc.pb.h"
#include "proto/don/v1/robot.grpc.pb.h"

namespace don::client {
namespace {

namespace fs = std::filesystem;
using Kind = FlagSpec::Kind;

std::string FormatPose(const v1::Pose& pose) {
  const v1::Vector3& t = pose.translation_m();
  const v1::Quaternion& q = pose.rotation();
  return absl::StrFormat("xyz (%.4f, %.4f, %.4f) m  wxyz (%.4f, %.4f, %.4f, %.4f)", t.x(), t.y(),
                         t.z(), q.w(), q.x(), q.y(), q.z());
}

void PrintStatus(std::ostream& out, const v1::RobotStatus& s) {
  out << "robot (" << s.backend() << "): " << (s.estopped() ? "E-STOPPED" : "ready")
      << ", gripper " << (s.gripper_closed() ? "closed" : "open") << ", "
      << (s.busy_with().empty() ? "idle" : "busy with " + s.busy_with()) << "\n";
  out << "  X_WE: " << FormatPose(s.x_we()) << "\n";
  out << "  X_WC: " << FormatPose(s.x_wc()) << "\n";
  out << "  X_EC: " << FormatPose(s.x_ec()) << "\n";
  const v1::CameraIntrinsics& c = s.camera();
  out << absl::StrFormat("  camera: %dx%d  fx %.2f fy %.2f  cx %.2f cy %.2f\n", c.width(),
                         c.height(), c.fx(), c.fy(), c.cx(), c.cy());
  if (s.estopped()) out << "  clear the e-stop with `donctl robot reset`\n";
}

using StatusCall = std::function<grpc::Status(v1::RobotService::Stub&, grpc::ClientContext*,
                                              v1::RobotStatus*)>;

int RunStatusCall(Context& context, const StatusCall& rpc, const std::string& done) {
  auto stub = v1::RobotService::NewStub(context.channel());
  auto call = context.NewCall();
  v1::RobotStatus status;
  grpc::Status result = rpc(*stub, call.get(), &status);
  if (!result.ok()) return context.Fail(result);
  context.Emit(ToValue(status), [&] {
    if (!done.empty()) context.out() << done << "\n";
    PrintStatus(context.out(), status);
  });
  return kExitOk;
}

int Status(Context& context, const ParsedArgs&) {
  return RunStatusCall(
      context,
      [](v1::RobotService::Stub& stub, grpc::ClientContext* call, v1::RobotStatus* out) {
        return stub.GetStatus(call, v1::GetRobotStatusRequest(), out);
      },
      "");
}

int EStop(Context& context, const ParsedArgs&) {
  return RunStatusCall(
      context,
      [](v1::RobotService::Stub& stub, grpc::ClientContext* call, v1::RobotStatus* out) {
        return stub.EStop(call, v1::EStopRequest(), out);
      },
      "e-stop latched");
}

int Reset(Context& context, const ParsedArgs&) {
  return RunStatusCall(
      context,
      [](v1::RobotService::Stub& stub, grpc::ClientContext* call, v1::RobotStatus* out) {
        return stub.Reset(call, v1::ResetRequest(), out);
      },
      "reset");
}

int Gripper(Context& context, const ParsedArgs& args) {
  const std::string& state = args.positionals()[0];
  if (state != "open" && state != "close") {
    return context.Fail(kExitUsage, absl::StrCat("expects open or close, got \"", state, "\""));
  }
  v1::SetGripperRequest request;
  request.set_closed(state == "close");
  return RunStatusCall(
      context,
      [&](v1::RobotService::Stub& stub, grpc::ClientContext* call, v1::RobotStatus* out) {
        return stub.SetGripper(call, request, out);
      },
      state == "close" ? "gripper closed" : "gripper opened");
}

int Move(Context& context, const ParsedArgs& args) {
  const std::string frame = args.String("frame", "camera");
  if (frame != "camera" && frame != "end-effector") {
    return context.Fail(kExitUsage,
                        absl::StrCat("--frame: \"", frame, "\" is neither camera nor end-effector"));
  }
  std::vector<double> xyz, wxyz;
  if (!ParseNumbers(args.String("xyz"), 3, &xyz)) {
    return context.Fail(kExitUsage, "--xyz must be X,Y,Z in metres (robot base frame)");
  }
  if (!ParseNumbers(args.String("wxyz", "1,0,0,0"), 4, &wxyz)) {
    return context.Fail(kExitUsage, "--wxyz must be a unit quaternion W,X,Y,Z");
  }
  v1::Pose pose;
  pose.mutable_translation_m()->set_x(xyz[0]);
  pose.mutable_translation_m()->set_y(xyz[1]);
  pose.mutable_translation_m()->set_z(xyz[2]);
  pose.mutable_rotation()->set_w(wxyz[0]);
  pose.mutable_rotation()->set_x(wxyz[1]);
  pose.mutable_rotation()->set_y(wxyz[2]);
  pose.mutable_rotation()->set_z(wxyz[3]);
  if (frame == "camera") {
    v1::MoveCameraRequest request;
    *request.mutable_x_wc() = pose;
    return RunStatusCall(
        context,
        [&](v1::RobotService::Stub& stub, grpc::ClientContext* call, v1::RobotStatus* out) {
          return stub.MoveCamera(call, request, out);
        },
        "moved the camera");
  }
  v1::MoveEndEffectorRequest request;
  *request.mutable_x_we() = pose;
  return RunStatusCall(
      context,
      [&](v1::RobotService::Stub& stub, grpc::ClientContext* call, v1::RobotStatus* out) {
        return stub.MoveEndEffector(call, request, out);
      },
      "moved the end effector");
}

int Capture(Context& context, const ParsedArgs& args) {
  auto stub = v1::RobotService::NewStub(context.channel());
  auto call = context.NewCall();
  v1::CaptureResponse frame;
  grpc::Status status = stub->Capture(call.get(), v1::CaptureRequest(), &frame);
  if (!status.ok()) return context.Fail(status);
  const std::string prefix = args.String("out", "capture");
  const fs::path rgb_path = prefix + "_rgb.png", depth_path = prefix + "_depth.png";
  std::error_code error;
  if (rgb_path.has_parent_path()) fs::create_directories(rgb_path.parent_path(), error);
  if (absl::Status written = WritePng(rgb_path, frame.rgb()); !written.ok()) {
    return context.Fail(written);
  }
  if (absl::Status written = WritePng(depth_path, frame.depth()); !written.ok()) {
    return context.Fail(written);
  }
  // The images went to files; the rest of the response is the output.
  v1::CaptureResponse metadata = frame;
  metadata.mutable_rgb()->clear_data();
  metadata.mutable_depth()->clear_data();
  google::protobuf::Value out;
  auto& fields = *out.mutable_struct_value()->mutable_fields();
  fields["capture"] = ToValue(metadata);
  fields["rgb_png"] = StringValue(rgb_path.string());
  fields["depth_png"] = StringValue(depth_path.string());
  context.Emit(out, [&] {
    context.out() << absl::StrFormat("captured %dx%d at t = %d ns\n", frame.rgb().width(),
                                     frame.rgb().height(), frame.timestamp_ns());
    context.out() << "  X_WC: " << FormatPose(frame.x_wc()) << "\n";
    context.out() << "  wrote " << rgb_path.string() << " and " << depth_path.string()
                  << " (16-bit depth, mm)\n";
  });
  return kExitOk;
}

void PrintCalibration(std::ostream& out, const v1::HandEyeCalibration& c) {
  out << "hand-eye calibration from " << (c.job().empty() ? "-" : c.job()) << ", "
      << FormatTime(c.create_time()) << "\n";
  out << "  X_EC:   " << FormatPose(c.x_ec()) << "\n";
  out << "  before: " << FormatPose(c.x_ec_before())
      << absl::StrFormat("  (moved %.3f deg, %.2f mm)\n", c.change_rotation_deg(),
                         c.change_translation_mm());
  out << absl::StrFormat("  rms %.3f px over %d of %d views", c.rms_px(), c.views_used(),
                         c.views_planned());
  if (c.views_unreachable() > 0) out << absl::StrFormat(" (%d unreachable)", c.views_unreachable());
  out << absl::StrFormat("; closed form (%s) %.3f px\n", c.closed_form_method(),
                         c.closed_form_rms_px());
  const v1::Vector3& r = c.rotation_std_deg();
  const v1::Vector3& t = c.translation_std_mm();
  out << absl::StrFormat(
      "  1-sigma: rotation %.3f deg (camera x %.3f, y %.3f, z %.3f), translation %.2f mm "
      "(flange x %.2f, y %.2f, z %.2f)\n",
      c.rotation_std_total_deg(), r.x(), r.y(), r.z(), c.translation_std_total_mm(), t.x(), t.y(),
      t.z());
  out << absl::StrFormat("  board: %d x %d inner corners, %.1f mm squares, X_WB: ",
                         c.board().inner_cols(), c.board().inner_rows(), c.board().square_size_mm())
      << FormatPose(c.x_wb()) << "\n";
}

/// "9x6" into 9 columns and 6 rows.
bool ParseBoard(const std::string& text, int* cols, int* rows) {
  const std::vector<std::string> parts = absl::StrSplit(text, 'x');
  return parts.size() == 2 && absl::SimpleAtoi(parts[0], cols) && absl::SimpleAtoi(parts[1], rows);
}

int Calibrate(Context& context, const ParsedArgs& args) {
  v1::CalibrateRequest request;
  request.set_request_id(args.String("request-id", NewRequestId()));
  if (args.Has("board")) {
    int cols = 0, rows = 0;
    if (!ParseBoard(args.String("board"), &cols, &rows)) {
      return context.Fail(kExitUsage, "--board must be COLSxROWS inner corners, e.g. 9x6");
    }
    request.mutable_board()->set_inner_cols(cols);
    request.mutable_board()->set_inner_rows(rows);
  }
  if (args.Has("square-mm")) request.mutable_board()->set_square_size_mm(args.Double("square-mm"));
  if (args.Has("board-center")) {
    std::vector<double> xyz;
    if (!ParseNumbers(args.String("board-center"), 3, &xyz)) {
      return context.Fail(kExitUsage, "--board-center must be X,Y,Z in metres (robot base frame)");
    }
    request.mutable_board_center_w()->set_x(xyz[0]);
    request.mutable_board_center_w()->set_y(xyz[1]);
    request.mutable_board_center_w()->set_z(xyz[2]);
  }
  request.set_view_count(static_cast<int>(args.Int("views", 0)));
  request.set_seed(static_cast<uint32_t>(args.Int("seed", 0)));
  auto stub = v1::CalibrationService::NewStub(context.channel());
  auto call = context.NewCall();
  v1::Job job;
  grpc::Status status = stub->Calibrate(call.get(), request, &job);
  if (!status.ok()) return context.Fail(status);
  return FinishJob(context, args, "calibrating", job, [&](const v1::Job& done) {
    PrintCalibration(context.out(), done.calibration());
    context.out() << "  stored and in use: captures report poses through this X_EC\n";
  });
}

int Calibration(Context& context, const ParsedArgs&) {
  auto stub = v1::CalibrationService::NewStub(context.channel());
  auto call = context.NewCall();
  v1::HandEyeCalibration calibration;
  grpc::Status status = stub->GetCalibration(call.get(), v1::GetCalibrationRequest(), &calibration);
  if (!status.ok()) return context.Fail(status);
  context.Emit(ToValue(calibration), [&] { PrintCalibration(context.out(), calibration); });
  return kExitOk;
}

Command Simple(const std::string& verb, const std::string& summary,
               std::function<int(Context&, const ParsedArgs&)> run) {
  Command command;
  command.group = "robot";
  command.verb = verb;
  command.summary = summary;
  command.run = std::move(run);
  return command;
}

}  // namespace

std::vector<Command> RobotCommands() {
  Command status = Simple("status", "show the robot: e-stop, gripper, poses, camera, holder",
                          Status);
  Command estop = Simple("estop", "latch the e-stop now (never refused; a running job fails)",
                         EStop);
  Command reset = Simple("reset", "clear the e-stop", Reset);
  Command capture = Simple(
      "capture", "capture one RGBD frame; writes OUT_rgb.png and OUT_depth.png", Capture);
  capture.flags = {{"out", Kind::kString, "PREFIX", "capture", "output path prefix"}};
  Command gripper = Simple("gripper", "open or close the gripper", Gripper);
  gripper.arguments = "open|close";
  gripper.min_positionals = gripper.max_positionals = 1;
  Command move = Simple("move", "move the camera (or end effector) to a pose in the base frame",
                        Move);
  move.flags = {
      {"frame", Kind::kString, "camera|end-effector", "camera", "which frame to move"},
      {"xyz", Kind::kString, "X,Y,Z", "", "position, metres, robot base frame (required)"},
      {"wxyz", Kind::kString, "W,X,Y,Z", "1,0,0,0", "orientation quaternion"},
  };
  move.field_flags = {{"X_WC", "--xyz/--wxyz"}, {"X_WE", "--xyz/--wxyz"}};
  Command calibrate = Simple(
      "calibrate",
      "hand-eye calibration: views around a chessboard, solve X_EC, store and apply it (a job)",
      Calibrate);
  calibrate.flags = {
      {"board", Kind::kString, "COLSxROWS", "9x6", "inner corners of the chessboard"},
      {"square-mm", Kind::kDouble, "MM", "30", "side of one square"},
      {"board-center", Kind::kString, "X,Y,Z", "workspace centre",
       "where the board's centre lies, metres, robot base frame"},
      {"views", Kind::kInt, "N", "16", "views to plan, 6..64"},
      {"seed", Kind::kInt, "N", "1", "jitter of the planned views"},
      {"request-id", Kind::kString, "ID", "random", "idempotency key"},
      {"detach", Kind::kBool, "", "", "print the job and return without waiting"},
  };
  calibrate.field_flags = {{"board", "--board"},
                           {"board.inner_cols", "--board"},
                           {"board.inner_rows", "--board"},
                           {"board.square_size_mm", "--square-mm"},
                           {"board_center_W", "--board-center"},
                           {"view_count", "--views"},
                           {"request_id", "--request-id"}};
  Command calibration =
      Simple("calibration", "show the stored hand-eye calibration (in use)", Calibration);
  return {status, estop, reset, capture, gripper, move, calibrate, calibration};
}

}  // namespace don::client
