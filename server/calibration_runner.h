#pragma once
// The CalibrateHandEye job: core's calib::CalibrateHandEyeWithRobot on the server's robot, then
// the result is stored (CalibrationStore) and applied (Robot::SetHandEyeExtrinsics), so that
// captures and scene collection report poses through it from then on.
//
// The job waits for the robot (RobotOwner::Acquire) and holds it throughout. With the simulated
// backend it first puts the chessboard target (built from the request's board) on the table at
// the sim's board place, alone (sim::ScopedChessboardTarget), and takes it away at the end,
// whatever happened. An e-stop fails the job (FAILED_PRECONDITION); a cancel stops it after the
// current view; nothing is stored or applied unless the solve succeeds.

#include <memory>
#include <string>

#include "Eigen/Core"
#include "absl/status/status.h"
#include "proto/don/v1/calibration.pb.h"
#include "server/calibration_store.h"
#include "server/job_queue.h"
#include "server/robot_owner.h"

namespace don::robot {
class SimRobot;
}

namespace don::server {

inline constexpr char kCalibrateHandEyeJobType[] = "calibrate_hand_eye";

/// INVALID_ARGUMENT naming the field (board.inner_cols, view_count, ...).
absl::Status ValidateCalibrateRequest(const v1::CalibrateRequest& request);

class CalibrationRunner {
 public:
  /// Pointers must outlive the runner. `sim_robot`: the simulated robot `owner` owns (for its
  /// world), or null for a real robot. `board_place_W`: where the board's centre is by default
  /// (and, in simulation, where the board is put).
  CalibrationRunner(RobotOwner* owner, robot::SimRobot* sim_robot, CalibrationStore* store,
                    const Eigen::Vector3d& board_place_W)
      : owner_(owner), sim_robot_(sim_robot), store_(store), board_place_W_(board_place_W) {}

  /// The job handler (params: CalibrateRequest as JSON; result: HandEyeCalibration).
  absl::Status Run(JobContext& context);

 private:
  RobotOwner* owner_;
  robot::SimRobot* sim_robot_;
  CalibrationStore* store_;
  Eigen::Vector3d board_place_W_;
};

}  // namespace don::server
