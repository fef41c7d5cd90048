#pragma once
// Scanning a scene with a robot's wrist camera into a scene log (paper appendix A).
//
// The robot follows a scan trajectory; since the arm reports its pose continuously, keyframes
// are chosen from the trajectory's poses by camera motion (SelectFramesByMotion) and captured
// there — the same frames a 30 Hz recording thinned afterwards would keep.

#include <functional>
#include <vector>

#include "absl/status/statusor.h"
#include "core/robot/robot.h"
#include "core/scene/frame_selection.h"
#include "core/scene/scene_log.h"
#include "core/robot/scan_trajectory.h"

namespace don::robot {

struct ScanSummary {
  int trajectory_poses = 0;  ///< poses of the full trajectory (e.g. 2100 for 70 s at 30 Hz)
  int kept_frames = 0;       ///< frames captured and written
  double seconds = 0;        ///< wall time
};

/// Called after each captured frame with (frame index in the log, frames done, frames total).
using ScanFrameCallback = std::function<absl::Status(int index, const RgbdFrame& frame,
                                                     int done, int total)>;

/// Moves the robot through `trajectory`, captures the selected keyframes, and writes them to
/// `log` (which must be empty). Frame indices in the log are the trajectory sample indices.
/// Fails with the robot's status if it is e-stopped or a pose is unreachable; frames written
/// before the failure stay in the log (its pose file is flushed).
absl::StatusOr<ScanSummary> ScanScene(Robot& robot, const std::vector<robot::TimedPose>& trajectory,
                                      const scene::FrameSelectionOptions& selection,
                                      scene::SceneLog* log, const ScanFrameCallback& on_frame);

}  // namespace don::robot
