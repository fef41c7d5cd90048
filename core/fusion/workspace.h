#pragma once
// Where the object is, from the scan itself: the workspace that fusion crops to and change
// detection searches, so that a lab's own robot (any world frame W) needs no configuration.
//
// The gaze point. A tabletop scan keeps the object in view, so the cameras' optical axes pass
// near one point. With camera centre c_i and unit optical axis a_i (X_WC's +z), the point g that
// minimises the summed squared distance to the axes solves
//     sum_i (I - a_i a_i^T) g = sum_i (I - a_i a_i^T) c_i,
// a 3x3 system that is well conditioned when the axes come from different directions (a scan
// that only translates, or a single view, has parallel axes: then there is no gaze point).
//
// Up. W's axes are the lab's choice, so nothing here reads W's z. The table's plane and which
// side is up come from change detection (the largest plane that the cameras look down on and
// that nothing lies below); an explicit `up_W` restores the old "within 15 degrees of +z" rule.
//
// Frames and units: W, metres. Thread safety: pure functions.

#include <optional>
#include <string>
#include <vector>

#include "Eigen/Core"
#include "absl/status/statusor.h"
#include "core/geometry/rigid_transform.h"
#include "core/scene/scene_log.h"

namespace don::fusion {

/// The user's overrides; every unset field is estimated from the scan.
struct WorkspaceOptions {
  std::optional<Eigen::Vector3d> centre_W;  ///< default: the scan's gaze point
  std::optional<Eigen::Vector3d> up_W;      ///< default: from the table plane (any length > 0)
  /// Fusion keeps depth within this distance of the centre, and change detection searches
  /// objects within it (measured along the table).
  double radius_m = 0.55;
};

struct Workspace {
  Eigen::Vector3d centre_W = Eigen::Vector3d::Zero();
  bool centre_estimated = false;          ///< true: the gaze point; false: given by the user
  std::optional<Eigen::Vector3d> up_W;    ///< unit; only when given by the user
  double radius_m = 0.55;
  double gaze_rms_m = 0;                  ///< RMS distance of the optical axes to the centre
  std::vector<Eigen::Vector3d> camera_positions_W;  ///< one per posed frame
  std::vector<Eigen::Vector3d> camera_axes_W;       ///< unit optical axes, same order

  /// "centre (x, y, z) (the scan's gaze point), radius 0.55 m" for messages.
  std::string Describe() const;
};

/// INVALID_ARGUMENT (naming the field) for a non-finite centre or up, a zero up vector or a
/// radius outside [0.05, 5] m. ResolveWorkspace calls it; front ends call it to reject a
/// request before queueing it.
absl::Status ValidateWorkspaceOptions(const WorkspaceOptions& options);

/// The point nearest to all optical axes of `X_WC` (see the header comment), and the RMS
/// distance of the axes to it. FAILED_PRECONDITION when fewer than 2 poses are given, the axes
/// are (nearly) parallel, or the point lies behind the cameras.
absl::StatusOr<Eigen::Vector3d> EstimateGazePoint(const std::vector<geometry::RigidTransform>& X_WC,
                                                  double* rms_m = nullptr);

/// The workspace of a scene log: overrides where given, the gaze point of all posed frames
/// (pose_data.yaml may list more poses than frames with images; all are used) otherwise.
/// INVALID_ARGUMENT as ValidateWorkspaceOptions; FAILED_PRECONDITION (naming --workspace-centre) when the gaze point cannot be
/// estimated.
absl::StatusOr<Workspace> ResolveWorkspace(const scene::SceneLog& log,
                                           const WorkspaceOptions& options);

}  // namespace don::fusion
