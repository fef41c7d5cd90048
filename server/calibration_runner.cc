#include "server/calibration_runner.h"

#include <cmath>
#include <functional>
#include <random>

#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"
#include "core/calib/robot_calibration.h"
#include "core/common/status_macros.h"
#include "core/sim_robot/sim_robot.h"
#include "core/sim/chessboard_target.h"
#include "google/protobuf/util/json_util.h"
#include "server/log.h"
#include "server/proto_convert.h"
#include "server/resource_names.h"

namespace don::server {
namespace {

constexpr double kDegPerRad = 180.0 / M_PI;

calib::ChessboardGeometry BoardOf(const v1::ChessboardSpec& spec) {
  calib::ChessboardGeometry board;
  if (spec.inner_cols() != 0) board.inner_cols = spec.inner_cols();
  if (spec.inner_rows() != 0) board.inner_rows = spec.inner_rows();
  if (spec.square_size_mm() != 0) board.square_size_m = spec.square_size_mm() * 1e-3;
  return board;
}

v1::ChessboardSpec SpecOf(const calib::ChessboardGeometry& board) {
  v1::ChessboardSpec spec;
  spec.set_inner_cols(board.inner_cols);
  spec.set_inner_rows(board.inner_rows);
  spec.set_square_size_mm(board.square_size_m * 1e3);
  return spec;
}

void VectorToProto(const Eigen::Vector3d& v, v1::Vector3* proto) {
  proto->set_x(v.x());
  proto->set_y(v.y());
  proto->set_z(v.z());
}

v1::HandEyeCalibration ToProto(const calib::RobotCalibrationResult& result,
                               const calib::ChessboardGeometry& board,
                               const geometry::PinholeCamera& camera, const std::string& job_id) {
  const calib::HandEyeResult& r = result.hand_eye;
  v1::HandEyeCalibration proto;
  PoseToProto(r.X_EC, proto.mutable_x_ec());
  PoseToProto(result.X_EC_before, proto.mutable_x_ec_before());
  PoseToProto(r.X_WB, proto.mutable_x_wb());
  *proto.mutable_board() = SpecOf(board);
  CameraToProto(camera, proto.mutable_camera());
  proto.set_rms_px(r.rms_px);
  proto.set_closed_form_rms_px(r.closed_form_rms_px);
  proto.set_closed_form_method(r.closed_form_method);
  VectorToProto(r.rotation_std_deg, proto.mutable_rotation_std_deg());
  VectorToProto(r.translation_std_mm, proto.mutable_translation_std_mm());
  proto.set_rotation_std_total_deg(r.rotation_std_total_deg);
  proto.set_translation_std_total_mm(r.translation_std_total_mm);
  proto.set_change_rotation_deg(geometry::RotationAngleBetween(r.X_EC, result.X_EC_before) *
                                kDegPerRad);
  proto.set_change_translation_mm(geometry::TranslationBetween(r.X_EC, result.X_EC_before) * 1e3);
  proto.set_views_planned(result.views_planned);
  proto.set_views_used(result.views_board_found);
  proto.set_views_unreachable(result.views_unreachable);
  proto.set_job(MakeName("jobs", job_id));
  TimestampFromNs(NowNs(), proto.mutable_create_time());
  return proto;
}

}  // namespace

absl::Status ValidateCalibrateRequest(const v1::CalibrateRequest& request) {
  if (request.request_id().size() > 128) {
    return absl::InvalidArgumentError("request_id has more than 128 characters");
  }
  const v1::ChessboardSpec& spec = request.board();
  for (const auto& [value, field] : {std::pair{spec.inner_cols(), "board.inner_cols"},
                                     std::pair{spec.inner_rows(), "board.inner_rows"}}) {
    if (value != 0 && (value < 3 || value > 30)) {
      return absl::InvalidArgumentError(
          absl::StrFormat("%s is %d; it must be 3..30 inner corners (0 = default)", field, value));
    }
  }
  if (spec.square_size_mm() != 0 && !(spec.square_size_mm() >= 5 && spec.square_size_mm() <= 200)) {
    return absl::InvalidArgumentError(absl::StrFormat(
        "board.square_size_mm is %g; it must be in [5, 200] (0 = 30)", spec.square_size_mm()));
  }
  const calib::ChessboardGeometry board = BoardOf(spec);
  if ((board.inner_cols + board.inner_rows) % 2 == 0) {
    return absl::InvalidArgumentError(absl::StrFormat(
        "board: a %d x %d board looks the same turned half round, so its corners cannot be "
        "numbered alike in every view; use one with inner_cols + inner_rows odd (e.g. 9 x 6)",
        board.inner_cols, board.inner_rows));
  }
  if (request.has_board_center_w()) {
    const v1::Vector3& p = request.board_center_w();
    if (!std::isfinite(p.x()) || !std::isfinite(p.y()) || !std::isfinite(p.z()) ||
        std::hypot(p.x(), p.y(), p.z()) > 3.0) {
      return absl::InvalidArgumentError(absl::StrFormat(
          "board_center_W (%g, %g, %g) m must be finite and within 3 m of the robot base", p.x(),
          p.y(), p.z()));
    }
  }
  if (request.view_count() != 0 && (request.view_count() < 6 || request.view_count() > 64)) {
    return absl::InvalidArgumentError(
        absl::StrFormat("view_count is %d; it must be 6..64 (0 = 16)", request.view_count()));
  }
  return absl::OkStatus();
}

absl::Status CalibrationRunner::Run(JobContext& context) {
  v1::CalibrateRequest request;
  const auto parsed = google::protobuf::util::JsonStringToMessage(context.params(), &request);
  if (!parsed.ok()) {
    return absl::DataLossError(
        absl::StrCat("job params are not a CalibrateRequest: ", parsed.ToString()));
  }
  calib::RobotCalibrationOptions options;
  options.board = BoardOf(request.board());
  const Eigen::Vector3d board_center_W =
      request.has_board_center_w()
          ? Eigen::Vector3d(request.board_center_w().x(), request.board_center_w().y(),
                            request.board_center_w().z())
          : board_place_W_;
  options.X_WB_guess = calib::BoardLyingFlat_WB(options.board, board_center_W);
  if (request.view_count() != 0) options.views.num_views = request.view_count();
  options.views.seed = request.seed() == 0 ? 1 : request.seed();

  DON_RETURN_IF_ERROR(context.ReportProgress(0.0, "waiting for the robot"));
  DON_ASSIGN_OR_RETURN(
      RobotOwner::Lease lease,
      owner_->Acquire(MakeName("jobs", context.id()), [&] { return context.stop_requested(); }));
  std::unique_ptr<sim::ScopedChessboardTarget> target;
  if (sim_robot_ != nullptr) {
    // The simulated lab's board: at its place, a little off and turned (drawn from the job),
    // so that the guess is only a guess.
    std::mt19937 rng(static_cast<uint32_t>(std::hash<std::string>{}(context.id())));
    std::uniform_real_distribution<double> unit(-1.0, 1.0);
    geometry::RigidTransform X_WO = geometry::RigidTransform::Identity();
    X_WO.linear() =
        Eigen::AngleAxisd(10.0 / kDegPerRad * unit(rng), Eigen::Vector3d::UnitZ()).matrix();
    X_WO.translation() = Eigen::Vector3d(board_place_W_.x() + 0.02 * unit(rng),
                                         board_place_W_.y() + 0.02 * unit(rng), 0);
    sim::ChessboardTargetOptions target_options;
    target_options.inner_cols = options.board.inner_cols;
    target_options.inner_rows = options.board.inner_rows;
    target_options.square_size_m = options.board.square_size_m;
    DON_ASSIGN_OR_RETURN(
        target, sim::ScopedChessboardTarget::Place(&sim_robot_->world(), X_WO, target_options));
  }
  robot::Robot& robot = lease.robot();
  DON_ASSIGN_OR_RETURN(const calib::RobotCalibrationResult result,
                       calib::CalibrateHandEyeWithRobot(robot, options, [&](int done, int total) {
                         return context.ReportProgress(0.95 * done / total,
                                                       absl::StrFormat("view %d/%d", done, total));
                       }));
  if (target) DON_RETURN_IF_ERROR(target->Remove());

  const v1::HandEyeCalibration calibration =
      ToProto(result, options.board, robot.camera(), context.id());
  // Applied first (the robot checks it), then stored; a failed store puts the old one back.
  DON_RETURN_IF_ERROR(robot.SetHandEyeExtrinsics(result.hand_eye.X_EC));
  if (absl::Status saved = store_->Save(calibration); !saved.ok()) {
    (void)robot.SetHandEyeExtrinsics(result.X_EC_before);
    return saved;
  }
  std::string result_json;
  if (!google::protobuf::util::MessageToJsonString(calibration, &result_json).ok()) {
    return absl::InternalError("cannot serialise the job result");
  }
  DON_RETURN_IF_ERROR(context.SetResult(result_json));
  LogEvent("hand_eye_calibrated",
           {{"job", MakeName("jobs", context.id())},
            {"views", absl::StrFormat("%d/%d", result.views_board_found, result.views_planned)},
            {"rms_px", absl::StrFormat("%.3f", calibration.rms_px())},
            {"change_deg", absl::StrFormat("%.3f", calibration.change_rotation_deg())},
            {"change_mm", absl::StrFormat("%.2f", calibration.change_translation_mm())},
            {"std_deg", absl::StrFormat("%.3f", calibration.rotation_std_total_deg())},
            {"std_mm", absl::StrFormat("%.2f", calibration.translation_std_total_mm())}});
  return absl::OkStatus();
}

}  // namespace don::server
