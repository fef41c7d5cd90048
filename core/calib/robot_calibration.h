#pragma once
// Hand-eye calibration driven by the robot: plan viewpoints around a chessboard lying at a
// roughly known place, move the wrist camera through them, capture, detect the board, and solve
// X_EC with SolveHandEye (calib/hand_eye.h).
//
// Frames: W robot base, E end effector, C camera (OpenCV), B the board (calib/chessboard.h:
// origin at the first inner corner, x_B along a row, z_B into the board). Metres and radians
// unless a name says otherwise.
//
// Viewpoints (PlanCalibrationViews). The camera looks at the board's centre from a distance at
// which the board's checkered area (its circumscribed circle) fills `fill_fraction` of the
// image's half height, so the whole board stays in view at any roll and with a few centimetres
// of error in the board guess or the extrinsics. View k sits at azimuth 2 pi (k + jitter) / N
// around the board normal, tilted from the normal by an angle spread over [tilt_min, tilt_max]
// (>= 30 degrees: steep views determine the rotation about the optical axis, see hand_eye.h),
// and rolled about its optical axis by up to +-roll_max. Successive views therefore differ by
// rotations about the board normal, about horizontal axes and about the optical axis: at least
// two non-parallel axes, as hand-eye calibration needs. The camera poses are reached through
// the extrinsics in use (Robot::MoveCamera), which need only be roughly right.
//
// Errors: INVALID_ARGUMENT for bad options (and from SolveHandEye for degenerate motion, e.g.
// views given explicitly that differ by pure translation); FAILED_PRECONDITION when the board is
// found in no view, or in fewer than `min_views_found` ("found in 4 of 16 views"), and whatever
// the robot reports (FAILED_PRECONDITION when e-stopped). A view the robot cannot reach
// (INVALID_ARGUMENT or OUT_OF_RANGE from the move) is skipped and counted.
//
// Not thread-safe with respect to the robot: the caller owns the robot for the whole call.

#include <cstdint>
#include <functional>
#include <string>
#include <vector>

#include "absl/status/statusor.h"
#include "core/calib/chessboard.h"
#include "core/calib/hand_eye.h"
#include "core/geometry/camera.h"
#include "core/geometry/rigid_transform.h"
#include "core/robot/robot.h"

namespace don::calib {

struct CalibrationViewOptions {
  int num_views = 16;        ///< 3..256
  double tilt_min_deg = 30;  ///< from the board normal, [0, 80]
  double tilt_max_deg = 50;  ///< >= tilt_min_deg, <= 80
  double roll_max_deg = 60;  ///< about the optical axis, +-, [0, 180]
  /// Fraction of the image's half height that the board's circumscribed circle fills, (0, 1].
  double fill_fraction = 0.8;
  /// Aim points are spread over a disc of this radius around the board centre (metres).
  double aim_jitter_m = 0.015;
  uint32_t seed = 1;
};

/// Camera poses X_WC looking at the board at X_WB (see the file comment). INVALID_ARGUMENT for
/// options out of range or a bad board.
absl::StatusOr<std::vector<geometry::RigidTransform>> PlanCalibrationViews(
    const geometry::PinholeCamera& camera, const ChessboardGeometry& board,
    const geometry::RigidTransform& X_WB, const CalibrationViewOptions& options = {});

/// The centre of the board's inner-corner grid in W.
Eigen::Vector3d BoardCentre_W(const ChessboardGeometry& board,
                              const geometry::RigidTransform& X_WB);

/// X_WB of a board lying flat, face up, with its centre at `centre_W` and its rows along
/// world x turned by `yaw_rad` about world z (z_B points down, into the table).
geometry::RigidTransform BoardLyingFlat_WB(const ChessboardGeometry& board,
                                           const Eigen::Vector3d& centre_W, double yaw_rad = 0);

struct RobotCalibrationOptions {
  /// The board; `solver.board` is replaced by it.
  ChessboardGeometry board;
  /// Where the board is believed to be (only used to plan the views; the solve estimates it).
  geometry::RigidTransform X_WB_guess = geometry::RigidTransform::Identity();
  CalibrationViewOptions views;
  /// Camera poses to use instead of planned ones (e.g. a lab's own set); empty: planned.
  std::vector<geometry::RigidTransform> X_WC_views;
  HandEyeOptions solver;
  /// Fewest views with the board found to solve from, >= 3.
  int min_views_found = 6;
  /// Move back to the end-effector pose the robot had before (after the last capture).
  bool return_to_start = true;
};

struct RobotCalibrationResult {
  HandEyeResult hand_eye;
  /// The extrinsics in use when the calibration started (what the robot reported through).
  geometry::RigidTransform X_EC_before = geometry::RigidTransform::Identity();
  int views_planned = 0;
  int views_unreachable = 0;         ///< skipped: the robot could not reach them
  int views_board_found = 0;         ///< used in the solve
  std::vector<std::string> skipped;  ///< one line per skipped view: "view 3: board not found"
};

/// Called after each view with (views done, views total); a non-OK status stops the calibration
/// and is returned (e.g. a cancelled job).
using CalibrationProgress = std::function<absl::Status(int done, int total)>;

/// Runs the calibration (see the file comment). Does not change the robot's extrinsics: apply
/// the result with Robot::SetHandEyeExtrinsics.
absl::StatusOr<RobotCalibrationResult> CalibrateHandEyeWithRobot(
    robot::Robot& robot, const RobotCalibrationOptions& options,
    const CalibrationProgress& progress = nullptr);

/// Simulation and tests: `X_EC` moved by exactly `translation_m` along a random direction and
/// turned by exactly `rotation_rad` about a random axis, both drawn from `seed`:
/// X_EC * (Exp(rotation_rad a), translation_m d).
geometry::RigidTransform PerturbedMount(const geometry::RigidTransform& X_EC, double translation_m,
                                        double rotation_rad, uint32_t seed);

}  // namespace don::calib
