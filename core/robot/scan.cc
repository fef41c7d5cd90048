#include "core/robot/scan.h"

#include <chrono>

#include "absl/strings/str_cat.h"
#include "core/common/status_macros.h"

namespace don::robot {

absl::StatusOr<ScanSummary> ScanScene(Robot& robot, const std::vector<robot::TimedPose>& trajectory,
                                      const scene::FrameSelectionOptions& selection,
                                      scene::SceneLog* log, const ScanFrameCallback& on_frame) {
  if (trajectory.empty()) return absl::InvalidArgumentError("scan trajectory has no poses");
  if (!log->frames().empty()) {
    return absl::FailedPreconditionError(
        absl::StrCat("scene ", log->scene_dir().string(), " already has frames"));
  }
  const auto start = std::chrono::steady_clock::now();
  std::vector<geometry::RigidTransform> poses;
  poses.reserve(trajectory.size());
  for (const auto& pose : trajectory) poses.push_back(pose.X_WC);
  const std::vector<int> kept = scene::SelectFramesByMotion(poses, selection);

  ScanSummary summary;
  summary.trajectory_poses = static_cast<int>(trajectory.size());
  absl::Status status;
  for (size_t k = 0; k < kept.size() && status.ok(); ++k) {
    const int index = kept[k];
    status = robot.MoveCamera(trajectory[index].X_WC);
    if (!status.ok()) break;
    absl::StatusOr<RgbdFrame> frame = robot.Capture();
    if (!frame.ok()) {
      status = frame.status();
      break;
    }
    status = log->WriteFrame(index, frame->rgb, frame->depth_mm, frame->X_WC,
                             frame->timestamp_ns);
    if (status.ok() && on_frame) {
      status = on_frame(index, *frame, static_cast<int>(k) + 1, static_cast<int>(kept.size()));
    }
    if (status.ok()) ++summary.kept_frames;
  }
  DON_RETURN_IF_ERROR(log->Flush());
  DON_RETURN_IF_ERROR(status);
  summary.seconds =
      std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
  return summary;
}

}  // namespace don::robot
