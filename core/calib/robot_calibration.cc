#include "core/calib/robot_calibration.h"

#include <algorithm>
#include <cmath>
#include <random>

#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"
#include "absl/strings/str_join.h"
#include "core/common/status_macros.h"

namespace don::calib {
namespace {

using geometry::RigidTransform;

constexpr double kRadPerDeg = M_PI / 180.0;
// Low-discrepancy sequence in [0, 1): fractional parts of k times the golden ratio.
constexpr double kGoldenFraction = 0.6180339887498949;

double Fraction(double x) { return x - std::floor(x); }

absl::Status ValidateViewOptions(const CalibrationViewOptions& o) {
  if (o.num_views < 3 || o.num_views > 256) {
    return absl::InvalidArgumentError(
        absl::StrFormat("num_views is %d; it must be in [3, 256]", o.num_views));
  }
  if (!(o.tilt_min_deg >= 0 && o.tilt_min_deg <= o.tilt_max_deg && o.tilt_max_deg <= 80)) {
    return absl::InvalidArgumentError(
        absl::StrFormat("tilt range [%g, %g] degrees must lie within [0, 80] and be ordered",
                        o.tilt_min_deg, o.tilt_max_deg));
  }
  if (!(o.roll_max_deg >= 0 && o.roll_max_deg <= 180)) {
    return absl::InvalidArgumentError(
        absl::StrFormat("roll_max_deg is %g; it must be in [0, 180]", o.roll_max_deg));
  }
  if (!(o.fill_fraction > 0 && o.fill_fraction <= 1)) {
    return absl::InvalidArgumentError(
        absl::StrFormat("fill_fraction is %g; it must be in (0, 1]", o.fill_fraction));
  }
  if (!(o.aim_jitter_m >= 0 && o.aim_jitter_m <= 0.5)) {
    return absl::InvalidArgumentError(
        absl::StrFormat("aim_jitter_m is %g; it must be in [0, 0.5]", o.aim_jitter_m));
  }
  return absl::OkStatus();
}

bool IsUnreachable(const absl::Status& status) {
  return status.code() == absl::StatusCode::kInvalidArgument ||
         status.code() == absl::StatusCode::kOutOfRange;
}

// The centre of the inner-corner grid in B.
Eigen::Vector3d BoardCentre_B(const ChessboardGeometry& board) {
  return Eigen::Vector3d(0.5 * (board.inner_cols - 1) * board.square_size_m,
                         0.5 * (board.inner_rows - 1) * board.square_size_m, 0.0);
}

}  // namespace

Eigen::Vector3d BoardCentre_W(const ChessboardGeometry& board, const RigidTransform& X_WB) {
  return X_WB * BoardCentre_B(board);
}

RigidTransform BoardLyingFlat_WB(const ChessboardGeometry& board, const Eigen::Vector3d& centre_W,
                                 double yaw_rad) {
  // x_B = world x turned by yaw, z_B = -z_W (into the table), y_B = z_B x x_B.
  RigidTransform X_WB = RigidTransform::Identity();
  const Eigen::Matrix3d R_yaw = Eigen::AngleAxisd(yaw_rad, Eigen::Vector3d::UnitZ()).matrix();
  X_WB.linear() = R_yaw * Eigen::Vector3d(1, -1, -1).asDiagonal();
  X_WB.translation() = centre_W - X_WB.linear() * BoardCentre_B(board);
  return X_WB;
}

absl::StatusOr<std::vector<RigidTransform>> PlanCalibrationViews(
    const geometry::PinholeCamera& camera, const ChessboardGeometry& board,
    const RigidTransform& X_WB, const CalibrationViewOptions& options) {
  DON_RETURN_IF_ERROR(board.Validate());
  DON_RETURN_IF_ERROR(ValidateViewOptions(options));
  const Eigen::Vector3d centre_W = BoardCentre_W(board, X_WB);
  const Eigen::Vector3d a_W = X_WB.linear().col(0), b_W = X_WB.linear().col(1);
  const Eigen::Vector3d normal_W = -X_WB.linear().col(2);  // out of the printed face
  // The checkered area reaches one square beyond the outer inner corners.
  const double radius_m =
      0.5 * board.square_size_m * std::hypot(board.inner_cols + 1.0, board.inner_rows + 1.0);
  const double tan_half_fov =
      std::min(0.5 * camera.height() / camera.fy(), 0.5 * camera.width() / camera.fx());
  const double distance_m = radius_m / (options.fill_fraction * tan_half_fov);

  std::mt19937 rng(options.seed);
  std::uniform_real_distribution<double> unit(-1.0, 1.0);
  std::vector<RigidTransform> views;
  const int n = options.num_views;
  for (int k = 0; k < n; ++k) {
    const double azimuth = 2 * M_PI * (k + 0.25 * unit(rng)) / n;
    const double tilt =
        kRadPerDeg * (options.tilt_min_deg + (options.tilt_max_deg - options.tilt_min_deg) *
                                                 Fraction(0.5 + k * kGoldenFraction));
    const double roll =
        kRadPerDeg * options.roll_max_deg * (2 * Fraction(0.25 + 2 * k * kGoldenFraction) - 1);
    const Eigen::Vector3d aim_W =
        centre_W + options.aim_jitter_m * (unit(rng) * a_W + unit(rng) * b_W) / std::sqrt(2.0);
    const Eigen::Vector3d radial_W = std::cos(azimuth) * a_W + std::sin(azimuth) * b_W;
    const Eigen::Vector3d eye_W =
        aim_W + distance_m * (std::sin(tilt) * radial_W + std::cos(tilt) * normal_W);
    // Image up points away from the board centre: the board appears upright before the roll.
    views.push_back(geometry::LookAt(eye_W, aim_W, radial_W, roll));
  }
  return views;
}

absl::StatusOr<RobotCalibrationResult> CalibrateHandEyeWithRobot(
    robot::Robot& robot, const RobotCalibrationOptions& options,
    const CalibrationProgress& progress) {
  DON_RETURN_IF_ERROR(options.board.Validate());
  if (options.min_views_found < 3) {
    return absl::InvalidArgumentError(absl::StrFormat(
        "min_views_found is %d; hand-eye calibration needs at least 3", options.min_views_found));
  }
  DON_ASSIGN_OR_RETURN(const robot::RobotStatus start, robot.Status());
  if (start.estopped) {
    return absl::FailedPreconditionError("robot is e-stopped; reset it before calibrating");
  }
  const geometry::PinholeCamera camera = robot.camera();
  std::vector<RigidTransform> planned = options.X_WC_views;
  if (planned.empty()) {
    DON_ASSIGN_OR_RETURN(
        planned, PlanCalibrationViews(camera, options.board, options.X_WB_guess, options.views));
  }
  RobotCalibrationResult result;
  result.X_EC_before = start.X_EC;
  result.views_planned = static_cast<int>(planned.size());
  std::vector<HandEyeView> views;
  const int total = result.views_planned;
  for (int k = 0; k < total; ++k) {
    const absl::Status moved = robot.MoveCamera(planned[k]);
    if (IsUnreachable(moved)) {
      ++result.views_unreachable;
      result.skipped.push_back(absl::StrCat("view ", k, ": unreachable: ", moved.message()));
    } else {
      DON_RETURN_IF_ERROR(moved);
      DON_ASSIGN_OR_RETURN(const robot::RgbdFrame frame, robot.Capture());
      absl::StatusOr<ChessboardDetection> detection = DetectChessboard(frame.rgb, options.board);
      if (detection.ok()) {
        HandEyeView view;
        view.name = absl::StrCat("view ", k);
        // The robot reports X_WC through the extrinsics in use: X_WE = X_WC X_EC_before^-1.
        view.X_WE = frame.X_WC * start.X_EC.inverse();
        view.corners_px = std::move(detection->corners_px);
        views.push_back(std::move(view));
      } else if (detection.status().code() == absl::StatusCode::kNotFound) {
        result.skipped.push_back(absl::StrCat("view ", k, ": board not found"));
      } else {
        return detection.status();
      }
    }
    if (progress) DON_RETURN_IF_ERROR(progress(k + 1, total));
  }
  if (options.return_to_start) DON_RETURN_IF_ERROR(robot.MoveEndEffector(start.X_WE));

  result.views_board_found = static_cast<int>(views.size());
  const Eigen::Vector3d centre_W = BoardCentre_W(options.board, options.X_WB_guess);
  const std::string board_text =
      absl::StrFormat("%d x %d chessboard (%.1f mm squares)", options.board.inner_cols,
                      options.board.inner_rows, options.board.square_size_m * 1000);
  const std::string unreachable_text =
      result.views_unreachable == 0
          ? ""
          : absl::StrFormat("; %d of the views were unreachable", result.views_unreachable);
  if (views.empty()) {
    return absl::FailedPreconditionError(absl::StrFormat(
        "the %s was found in none of the %d views around (%.3f, %.3f, %.3f) m%s; check that it "
        "lies there face up, unoccluded, and matches the board given",
        board_text, total, centre_W.x(), centre_W.y(), centre_W.z(), unreachable_text));
  }
  if (result.views_board_found < options.min_views_found) {
    return absl::FailedPreconditionError(absl::StrFormat(
        "the %s was found in only %d of %d views (calibration needs %d)%s; skipped: %s", board_text,
        result.views_board_found, total, options.min_views_found, unreachable_text,
        absl::StrJoin(result.skipped, "; ")));
  }
  HandEyeOptions solver = options.solver;
  solver.board = options.board;
  DON_ASSIGN_OR_RETURN(result.hand_eye, SolveHandEye(camera, views, solver));
  return result;
}

RigidTransform PerturbedMount(const RigidTransform& X_EC, double translation_m, double rotation_rad,
                              uint32_t seed) {
  std::mt19937 rng(seed);
  std::normal_distribution<double> normal(0.0, 1.0);
  auto random_unit = [&] {
    Eigen::Vector3d v;
    do {
      v = Eigen::Vector3d(normal(rng), normal(rng), normal(rng));
    } while (v.norm() < 1e-6);
    return Eigen::Vector3d(v.normalized());
  };
  const Eigen::Vector3d axis = random_unit(), direction = random_unit();
  RigidTransform delta = RigidTransform::Identity();
  delta.linear() = Eigen::AngleAxisd(rotation_rad, axis).toRotationMatrix();
  delta.translation() = translation_m * direction;
  return X_EC * delta;
}

}  // namespace don::calib
